"""Built-in per-frame encoders (vgg16, resnet18/34/50, timm + efficientnet_lite0/1/2, pointnet, depth_cnn, deformation_histogram, indentation, state), registered in ENCODERS."""
