# @package _global_
# The main job's composition (make run), on the synthetic liver: contact_tcn as a deep ensemble of five
# (fusion, head) pairs over the same indentation features, each its own initial weights and loss; the force
# is their mean. Another specimen: data=synthetic_phantom (runs land in outputs/contact_tcn_ensemble_phantom/…).
# On a lab's own store (data.root=…) the synthetic block below is unused: the store is split as data.split says.
defaults:
  - override /data: synthetic_liver
  - override /model: contact_tcn

model:
  members: 5

data:
  synthetic:
    # four more recordings held out whole as test, beside the six recordings' blocked test blocks: presses
    # no training recording made, so the headline measures the model rather than how two presses land
    held_out: 4

callbacks:
  # an exponential moving average of the weights (decay 0.99: about the last 100 steps, two epochs); validation,
  # checkpoint selection and the test use it. The val MAE of the raw weights jumps by ±30 % from epoch to epoch,
  # and early stopping on it ended one CPU's run at epoch 18 and another's at 40 (docs/results.md)
  weight_averaging:
    _target_: lightning.pytorch.callbacks.EMAWeightAveraging
    decay: 0.99

task_name: contact_tcn_ensemble_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
