# @package _global_
# change_tcn_lite on the built-in synthetic phantom benchmark (Change-TCN).
defaults:
  - override /data: synthetic_phantom
  - override /model: change_tcn_lite

task_name: change_tcn_lite_phantom
