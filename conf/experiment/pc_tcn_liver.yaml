# @package _global_
# pc_tcn on the built-in synthetic liver benchmark (give data=gao2018 data.root=<dir> for a real recording).
defaults:
  - override /data: synthetic_liver
  - override /model: pc_tcn

task_name: pc_tcn_liver
