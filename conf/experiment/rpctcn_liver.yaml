# @package _global_
# rpctcn on the built-in synthetic liver benchmark (give data=gao2018 data.root=<dir> for a real recording).
defaults:
  - override /data: synthetic_liver
  - override /model: rpctcn

task_name: rpctcn_liver
