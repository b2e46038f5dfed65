# @package _global_
# change_dh_tcn_lite on the built-in synthetic liver benchmark (RPC-TCN with both slots against the rest state).
# Another specimen: data=synthetic_phantom (runs land in outputs/change_dh_tcn_lite_phantom/…).
defaults:
  - override /data: synthetic_liver
  - override /model: change_dh_tcn_lite

task_name: change_dh_tcn_lite_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
