# @package _global_
# the main job's composition (contact_tcn_ensemble_liver) on the synthetic phantom: contact_tcn as a deep ensemble
# of five (fusion, head) pairs over the same indentation features, each its own initial weights and loss; the
# force is their mean. On the phantom (seed 0) it is level with one member (docs/results.md).
defaults:
  - override /data: synthetic_phantom
  - override /model: contact_tcn

model:
  members: 5

task_name: contact_tcn_ensemble_phantom
