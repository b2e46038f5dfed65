# Small causal transformer over the 15 frames ending at the target (lookahead 0: streams without delay).
name: causal_transformer
window: 15
d_model: 64
n_heads: 4
n_layers: 2
