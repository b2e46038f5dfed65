# @package _global_
# rdhtcn_lite on the built-in synthetic phantom benchmark: EfficientNet-Lite0 ⊕ histogram of depth − rest depth → TCN.
defaults:
  - override /data: synthetic_phantom
  - override /model: rdhtcn_lite

task_name: rdhtcn_lite_phantom
