# @package _global_
# The 3-axis force on the built-in synthetic phantom benchmark: indentation and the tip's sideways velocity,
# x, y and z heads. `model.target=z` gives the same composition's z-only model (the comparison in docs/results.md).
defaults:
  - override /data: synthetic_phantom
  - override /model: contact_xyz_tcn

task_name: contact_xyz_phantom
