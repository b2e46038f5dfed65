# @package _global_
# contact_tcn on the built-in synthetic liver benchmark: indentation from the rest depth and the kinematics.
# Another specimen: data=synthetic_phantom (runs land in outputs/contact_tcn_phantom/…).
defaults:
  - override /data: synthetic_liver
  - override /model: contact_tcn

task_name: contact_tcn_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
