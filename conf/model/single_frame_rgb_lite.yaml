# Single-frame RGB: EfficientNet-Lite0 features (ImageNet weights from the PyPI wheel) of the target frame → MLP.
defaults:
  - encoder@encoders.rgb: efficientnet_lite0
  - fusion: concat
  - temporal: single_frame
  - _self_
