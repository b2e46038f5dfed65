# DGCNN points ⊕ robot state → gated sum → causal transformer (all three setnets components; lookahead 0).
defaults:
  - encoder@encoders.points: dgcnn
  - encoder@encoders.state: state
  - fusion: gated_sum
  - temporal: causal_transformer
  - _self_

encoders:
  state:
    fields: [2]  # the tip height only, as state_tcn (x-y speed would reveal contact)
