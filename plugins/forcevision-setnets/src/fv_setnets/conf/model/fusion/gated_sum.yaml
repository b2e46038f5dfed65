# Gated sum: each modality projected to d_model, mixed by per-channel softmax gates (out_dim = d_model).
name: gated_sum
d_model: 256
