# State + deformation → TCN: the tool-tip height with the depth CNN on depth − rest depth.
defaults:
  - encoder@encoders.state: state
  - encoder@encoders.deformation: depth_cnn_deformation
  - fusion: concat
  - temporal: tcn
  - _self_

encoders:
  state:
    fields: [2]  # the tip height only (as state_tcn): x-y speed would reveal contact
    names: [z0]  # what that column must hold (meta.state_fields): checked before training
