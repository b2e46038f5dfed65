# @package _global_
# dgcnn_transformer on the built-in synthetic liver benchmark: points and robot state, gated, causal head.
defaults:
  - override /data: synthetic_liver
  - override /model: dgcnn_transformer

task_name: dgcnn_transformer_liver
