# change_dh_tcn_lite with attention fusion: each slot projected to its own 256-d token (the 1280-d image features
# and the 13-bin histogram weigh alike), a transformer layer across the two tokens, their mean → TCN.
defaults:
  - encoder@encoders.rgb: efficientnet_lite0_change
  - encoder@encoders.deformation: deformation_histogram
  - fusion: attention
  - temporal: tcn
  - _self_
