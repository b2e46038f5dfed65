# @package _global_
# Table 1 of the paper with a pretrained image backbone offline (EfficientNet-Lite0 in the image slot) on the synthetic liver benchmark: single-frame RGB, RGB-TCN, PC-TCN and RPC-TCN
# × seeds, one multirun; at its end results.md / results.csv / mae_against_epoch.png land in the sweep dir.
#   python -m forcevision ablation sweep=ablation_lite_liver    (one data.margin for every job, from the heads it trains)
#   python -m forcevision ablation sweep=ablation_lite_liver -- data=synthetic_phantom    (the phantom's table)
defaults:
  - override /data: synthetic_liver

task_name: ablation_lite_${oc.select:data.synthetic.preset,custom}   # the sweep folder names the specimen
encoder_seed: 0      # one random backbone for every seed (as pretrained weights would be): seeds vary the head

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model: single_frame_rgb_lite,rgb_tcn_lite,pc_tcn,rpctcn_lite
      seed: 0,1,2
