# @package _global_
# Does history pay, and is it the tissue's hysteresis that makes it pay? One multirun on the synthetic liver
# benchmark: a single-frame and a temporal head on the same input (the tool-tip position from the robot
# state), each on the benchmark and on its elastic control (data.synthetic.elastic=true: the same scenes
# and presses with relaxation off). results.md rows: model [data.synthetic.elastic=...]. To add image models
# (model=single_frame_rgb,rgb_tcn,...) give the paper's image sizes back: data.synthetic.rgb_size=224
# data.synthetic.depth_size=151 (the small sizes below are for the state models, which read no image).
#   python -m forcevision ablation sweep=hysteresis_liver    (one data.margin for every job, from the heads it trains)
#   python -m forcevision ablation sweep=hysteresis_liver -- data=synthetic_phantom    (the phantom's)
defaults:
  - override /data: synthetic_liver

task_name: hysteresis_${oc.select:data.synthetic.preset,custom}   # the sweep folder names the specimen
encoder_seed: 0      # one random backbone for every seed (image models): seeds vary the head

# A larger draw of the same benchmark (same generator, preset and settings; 12 × 600 frames): the default
# 6 × 400 frames leave 80-frame test blocks, about one press each, too few to tell two heads apart. Images are
# made small because no model here reads them; the force and the state do not depend on the image size.
data:
  synthetic: {n_recordings: 12, frames: 600, rgb_size: 64, depth_size: 48}
  batch_size: 128

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model: single_frame_state,state_tcn
      data.synthetic.elastic: false,true
      seed: 0,1,2
