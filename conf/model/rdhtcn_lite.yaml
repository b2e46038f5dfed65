# RPC-TCN with the depth slot as a deformation histogram: EfficientNet-Lite0 (ImageNet) ⊕ histogram of depth − rest → concat → TCN.
defaults:
  - encoder@encoders.rgb: efficientnet_lite0
  - encoder@encoders.deformation: deformation_histogram
  - fusion: concat
  - temporal: tcn
  - _self_
