# PointNet classification backbone with input and feature transforms; 512-d first FC.
name: pointnet
transforms: true
