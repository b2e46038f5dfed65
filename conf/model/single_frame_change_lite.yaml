# Single-frame image change: EfficientNet-Lite0 features of the target frame minus its rest image → MLP.
defaults:
  - encoder@encoders.rgb: efficientnet_lite0_change
  - fusion: concat
  - temporal: single_frame
  - _self_
