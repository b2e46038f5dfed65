# Change-TCN: EfficientNet-Lite0 features of each frame minus its recording's rest image → TCN (the image slot as what changed).
defaults:
  - encoder@encoders.rgb: efficientnet_lite0_change
  - fusion: concat
  - temporal: tcn
  - _self_
