# DGCNN: three EdgeConv layers over 10-nearest-neighbour graphs (dynamic: recomputed in feature space),
# max + mean pooled, linear 256-d output; clouds are strided to at most 1024 points first.
name: dgcnn
k: 10
channels: [64, 64, 128]
out_dim: 256
