# VGG16 (torchvision); feature fc6 = ReLU(fc6), 4096-d, as the reference code.
name: vgg16
feature: fc6
pretrained: auto
weights_path: null
