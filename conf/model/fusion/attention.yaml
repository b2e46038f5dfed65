# Per-frame attention across modality tokens.
name: attention
d_model: 256
n_heads: 4
