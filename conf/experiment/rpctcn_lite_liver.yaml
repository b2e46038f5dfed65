# @package _global_
# The paper's composition with a pretrained image backbone that installs offline: EfficientNet-Lite0 (ImageNet
# weights from the PyPI wheel) ⊕ PointNet → concat → TCN, on the built-in synthetic liver benchmark.
# Another specimen: data=synthetic_phantom (runs land in outputs/rpctcn_lite_phantom/…).
defaults:
  - override /data: synthetic_liver
  - override /model: rpctcn_lite

task_name: rpctcn_lite_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
