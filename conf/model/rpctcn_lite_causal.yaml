# rpctcn_lite with the causal TCN: EfficientNet-Lite0 ⊕ PointNet → concat → TCN over the 14 past frames and the
# target (no lookahead: forcevision.inference.stream gives each frame's force as soon as the frame arrives).
defaults:
  - encoder@encoders.rgb: efficientnet_lite0
  - encoder@encoders.points: pointnet
  - fusion: concat
  - temporal: tcn_causal
  - _self_
