# @package _global_
# single_frame_change_lite on the built-in synthetic liver benchmark (Single-frame image change).
defaults:
  - override /data: synthetic_liver
  - override /model: single_frame_change_lite

task_name: single_frame_change_lite_liver
