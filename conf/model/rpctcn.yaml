# RPC-TCN (Gao et al. 2018): VGG16 ReLU(fc6) ⊕ PointNet (512) → concat (4608, derived) → TCN over 15 frames.
defaults:
  - encoder@encoders.rgb: vgg16
  - encoder@encoders.points: pointnet
  - fusion: concat
  - temporal: tcn
  - _self_
