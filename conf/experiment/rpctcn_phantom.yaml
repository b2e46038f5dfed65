# @package _global_
# rpctcn on the built-in synthetic phantom benchmark (give data=gao2018 data.root=<dir> for a real recording).
defaults:
  - override /data: synthetic_phantom
  - override /model: rpctcn

task_name: rpctcn_phantom
