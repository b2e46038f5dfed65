# RGB-TCN: EfficientNet-Lite0 features (ImageNet weights from the PyPI wheel) only → TCN.
defaults:
  - encoder@encoders.rgb: efficientnet_lite0
  - fusion: concat
  - temporal: tcn
  - _self_
