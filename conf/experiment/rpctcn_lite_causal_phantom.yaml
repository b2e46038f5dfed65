# @package _global_
# rpctcn_lite with a causal TCN (past frames only, lookahead 0; see conf/model/rpctcn_lite_causal.yaml): the
# composition to stream live without waiting for future frames, on the built-in synthetic phantom benchmark.
defaults:
  - override /data: synthetic_phantom
  - override /model: rpctcn_lite_causal

task_name: rpctcn_lite_causal_phantom
