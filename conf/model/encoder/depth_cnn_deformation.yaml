# A small 2-D CNN on depth minus the recording's rest depth (the dimple and the tools; data/deformation.py).
name: depth_cnn
input: deformation
pool: max
out_dim: 64
width: 16
