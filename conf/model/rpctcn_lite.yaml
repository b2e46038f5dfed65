# RPC-TCN with a pretrained image backbone offline: EfficientNet-Lite0 (ImageNet, PyPI weight wheel) ⊕ PointNet → concat → TCN.
defaults:
  - encoder@encoders.rgb: efficientnet_lite0
  - encoder@encoders.points: pointnet
  - fusion: concat
  - temporal: tcn
  - _self_
