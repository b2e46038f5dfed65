# @package _global_
# The main job's composition (make run), on the synthetic liver: contact_tcn as a deep ensemble of five
# (fusion, head) pairs over the same indentation features, each its own initial weights and loss; the force
# is their mean. Another specimen: data=synthetic_phantom (runs land in outputs/contact_tcn_ensemble_phantom/…).
defaults:
  - override /data: synthetic_liver
  - override /model: contact_tcn

model:
  members: 5

task_name: contact_tcn_ensemble_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
