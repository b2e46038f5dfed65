# Point Cloud-TCN: PointNet features only → TCN.
defaults:
  - encoder@encoders.points: pointnet
  - fusion: concat
  - temporal: tcn
  - _self_
