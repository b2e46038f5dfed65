# State-TCN: the tool-tip trajectory (robot state) → TCN over 15 frames; no images.
defaults:
  - encoder@encoders.state: state
  - fusion: concat
  - temporal: tcn
  - _self_

encoders:
  state:
    fields: [2]  # the tip height only: in contact the tip holds its place, so x-y speed would reveal contact
    names: [z0]  # what that column must hold (meta.state_fields): checked before training
