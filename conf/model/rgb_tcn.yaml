# RGB-TCN: VGG16 features only → TCN.
defaults:
  - encoder@encoders.rgb: vgg16
  - fusion: concat
  - temporal: tcn
  - _self_
