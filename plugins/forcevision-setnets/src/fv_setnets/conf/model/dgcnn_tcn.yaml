# pc_tcn with DGCNN in place of PointNet: DGCNN features → TCN over the centred 15-frame window.
defaults:
  - encoder@encoders.points: dgcnn
  - fusion: concat
  - temporal: tcn
  - _self_
