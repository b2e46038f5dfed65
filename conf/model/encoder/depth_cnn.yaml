# A small 2-D CNN on the depth image.
name: depth_cnn
