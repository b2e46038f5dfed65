# Deformation-TCN: a depth CNN on depth − rest depth (fitted on training frames, no labels) → TCN.
defaults:
  - encoder@encoders.deformation: depth_cnn_deformation
  - fusion: concat
  - temporal: tcn
  - _self_
