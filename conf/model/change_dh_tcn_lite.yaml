# RPC-TCN with both slots against the rest state: EfficientNet-Lite0 of frame − rest image ⊕ histogram of depth − rest depth → concat → TCN.
defaults:
  - encoder@encoders.rgb: efficientnet_lite0_change
  - encoder@encoders.deformation: deformation_histogram
  - fusion: concat
  - temporal: tcn
  - _self_
