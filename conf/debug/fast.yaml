# @package _global_
# One batch of train/val/test on tiny synthetic data (small frames): for smoke tests and config checks.
data:
  synthetic: {n_recordings: 1, frames: 64, rgb_size: 64, depth_size: 48, held_out: 0}
  points: {n: 512}
  batch_size: 4
trainer:
  fast_dev_run: true
  accelerator: cpu
extract:
  batch_size: 16
