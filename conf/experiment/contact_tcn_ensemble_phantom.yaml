# @package _global_
# the main job's composition (make run, on the liver): contact_tcn as a deep ensemble of five (fusion, head)
# pairs over the same indentation features, each its own initial weights and loss; the force is their mean.
# On the synthetic liver it is more accurate and far steadier over seeds than one member (docs/results.md).
defaults:
  - override /data: synthetic_phantom
  - override /model: contact_tcn

model:
  members: 5

task_name: contact_tcn_ensemble_phantom
