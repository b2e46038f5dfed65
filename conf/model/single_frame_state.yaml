# Single-frame state: the tool-tip position of the target frame alone → MLP (no history).
defaults:
  - encoder@encoders.state: state
  - fusion: concat
  - temporal: single_frame
  - _self_

encoders:
  state:
    fields: [2]  # the tip height only: in contact the tip holds its place, so x-y speed would reveal contact
    names: [z0]  # what that column must hold (meta.state_fields): checked before training
