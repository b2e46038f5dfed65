# @package _global_
# dh_tcn on the built-in synthetic liver benchmark: the depth slot as a histogram of depth − rest depth.
defaults:
  - override /data: synthetic_liver
  - override /model: dh_tcn

task_name: dh_tcn_liver
