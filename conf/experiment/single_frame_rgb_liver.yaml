# @package _global_
# single_frame_rgb on the built-in synthetic liver benchmark (give data=gao2018 data.root=<dir> for a real recording).
defaults:
  - override /data: synthetic_liver
  - override /model: single_frame_rgb

task_name: single_frame_rgb_liver
