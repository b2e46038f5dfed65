# @package _global_
# dh_tcn on the built-in synthetic liver benchmark: the depth slot as a histogram of depth − rest depth.
# Another specimen: data=synthetic_phantom (runs land in outputs/dh_tcn_phantom/…).
defaults:
  - override /data: synthetic_liver
  - override /model: dh_tcn

task_name: dh_tcn_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
