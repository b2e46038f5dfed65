# State + RGB → TCN: the tool-tip height with pretrained EfficientNet-Lite0 features of the frame.
defaults:
  - encoder@encoders.state: state
  - encoder@encoders.rgb: efficientnet_lite0
  - fusion: concat
  - temporal: tcn
  - _self_

encoders:
  state:
    fields: [2]  # the tip height only (as state_tcn): x-y speed would reveal contact
    names: [z0]  # what that column must hold (meta.state_fields): checked before training
