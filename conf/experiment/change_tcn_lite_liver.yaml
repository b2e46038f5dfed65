# @package _global_
# change_tcn_lite on the built-in synthetic liver benchmark (Change-TCN).
defaults:
  - override /data: synthetic_liver
  - override /model: change_tcn_lite

task_name: change_tcn_lite_liver
