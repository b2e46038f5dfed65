# Deformation-histogram TCN: the depth slot as the distribution of depth − rest depth (no place, no weights) → TCN.
defaults:
  - encoder@encoders.deformation: deformation_histogram
  - fusion: concat
  - temporal: tcn
  - _self_
