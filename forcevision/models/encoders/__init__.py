"""Built-in per-frame encoders (vgg16, resnet18/34/50, pointnet, depth_cnn), registered in ENCODERS."""
