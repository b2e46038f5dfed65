# @package _global_
# single_frame_rgb on the built-in synthetic phantom benchmark (give data=gao2018 data.root=<dir> for a real recording).
defaults:
  - override /data: synthetic_phantom
  - override /model: single_frame_rgb

task_name: single_frame_rgb_phantom
