# @package _global_
# Table 1 of the paper with the depth slot as a deformation histogram (depth − rest depth, no place, no weights) and EfficientNet-Lite0
# in the image slot, synthetic liver: single-frame RGB, RGB-TCN, DH-TCN, RDH-TCN × seeds, one multirun.
#   python -m forcevision ablation sweep=explore/ablation_lite_deformation_liver    (one data.margin for every job, from the heads it trains)
#   python -m forcevision ablation sweep=explore/ablation_lite_deformation_liver -- data=synthetic_phantom    (the phantom's table)
defaults:
  - override /data: synthetic_liver

task_name: ablation_lite_deformation_${oc.select:data.synthetic.preset,custom}   # the sweep folder names the specimen
encoder_seed: 0      # one random backbone for every seed (as pretrained weights would be): seeds vary the head

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model: single_frame_rgb_lite,rgb_tcn_lite,dh_tcn,rdhtcn_lite
      seed: 0,1,2
