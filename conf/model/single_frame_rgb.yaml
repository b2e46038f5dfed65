# Single-frame RGB: VGG16 features of the target frame → MLP.
defaults:
  - encoder@encoders.rgb: vgg16
  - fusion: concat
  - temporal: single_frame
  - _self_
