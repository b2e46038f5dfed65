# Concatenate modality features (out_dim = sum, derived).
name: concat
