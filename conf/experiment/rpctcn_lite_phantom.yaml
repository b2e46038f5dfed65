# @package _global_
# The paper's composition with a pretrained image backbone that installs offline: EfficientNet-Lite0 (ImageNet
# weights from the PyPI wheel) ⊕ PointNet → concat → TCN, on the built-in synthetic phantom benchmark.
defaults:
  - override /data: synthetic_phantom
  - override /model: rpctcn_lite

task_name: rpctcn_lite_phantom
