# @package _global_
# change_tcn_lite on the built-in synthetic liver benchmark (Change-TCN).
# Another specimen: data=synthetic_phantom (runs land in outputs/change_tcn_lite_phantom/…).
defaults:
  - override /data: synthetic_liver
  - override /model: change_tcn_lite

task_name: change_tcn_lite_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
