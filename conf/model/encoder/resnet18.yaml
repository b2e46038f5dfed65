# ResNet18, global-pooled 512-d.
name: resnet18
pretrained: auto
weights_path: null
