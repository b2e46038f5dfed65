# @package _global_
# Table 1 of the paper with both slots read against the recording's rest state, synthetic liver: EfficientNet-Lite0 of frame − rest image
# in the image slot, the deformation histogram (depth − rest depth) in the depth slot: single-frame, Change-TCN, DH-TCN, both → TCN × seeds.
#   python -m forcevision ablation sweep=ablation_lite_change_liver    (one data.margin for every job, from the heads it trains)
#   python -m forcevision ablation sweep=ablation_lite_change_liver -- data=synthetic_phantom    (the phantom's table)
defaults:
  - override /data: synthetic_liver

task_name: ablation_lite_change_${oc.select:data.synthetic.preset,custom}   # the sweep folder names the specimen
encoder_seed: 0      # one random backbone for every seed (as pretrained weights would be): seeds vary the head

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      model: single_frame_change_lite,change_tcn_lite,dh_tcn,change_dh_tcn_lite,change_dh_attention_tcn_lite
      seed: 0,1,2
  callbacks:
    results_table:
      ordering:   # the paper's claim, checked in results.md (forcevision.evaluation.paper_ordering)
        single: single_frame_change_lite
        image: change_tcn_lite
        depth: dh_tcn
        both: [change_dh_tcn_lite, change_dh_attention_tcn_lite]   # RPC-TCN: the fusion with the lower val MAE
