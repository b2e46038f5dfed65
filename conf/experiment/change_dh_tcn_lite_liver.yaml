# @package _global_
# change_dh_tcn_lite on the built-in synthetic liver benchmark (RPC-TCN with both slots against the rest state).
defaults:
  - override /data: synthetic_liver
  - override /model: change_dh_tcn_lite

task_name: change_dh_tcn_lite_liver
