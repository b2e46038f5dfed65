# @package _global_
# The paper's protocol (Gao et al. 2018, reference code): Adam lr 1e-5, MSE, batch 5, 10,000 epochs,
# lr × 0.1 every 1000 epochs — applied to the optimizer here (the reference code's decay changed a
# Python variable and never reached it) — and a random 80/5/15 split over windows.
optim:
  name: adam
  lr: 1.0e-5
  weight_decay: 0.0
  scheduler: step
  step_size: 1000
  gamma: 0.1
loss: mse
data:
  batch_size: 5
  split:
    method: random
    fractions: [0.8, 0.05, 0.15]
trainer:
  max_epochs: 10000
callbacks:
  early_stopping: null
