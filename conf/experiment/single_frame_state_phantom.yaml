# @package _global_
# single_frame_state on the built-in synthetic phantom benchmark: the robot state (tool-tip position) alone, no images.
defaults:
  - override /data: synthetic_phantom
  - override /model: single_frame_state

task_name: single_frame_state_phantom
