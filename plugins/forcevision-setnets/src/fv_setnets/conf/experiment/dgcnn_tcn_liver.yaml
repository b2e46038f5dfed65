# @package _global_
# dgcnn_tcn on the built-in synthetic liver benchmark: pc_tcn_liver with the DGCNN point encoder.
defaults:
  - override /data: synthetic_liver
  - override /model: dgcnn_tcn

task_name: dgcnn_tcn_liver
