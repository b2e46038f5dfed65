# @package _global_
# rgb_tcn on the built-in synthetic liver benchmark (give data=gao2018 data.root=<dir> for a real recording).
defaults:
  - override /data: synthetic_liver
  - override /model: rgb_tcn

task_name: rgb_tcn_liver
