# @package _global_
# rgb_tcn on the built-in synthetic phantom benchmark (give data=gao2018 data.root=<dir> for a real recording).
defaults:
  - override /data: synthetic_phantom
  - override /model: rgb_tcn

task_name: rgb_tcn_phantom
