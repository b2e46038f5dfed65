# LSTM over a centred 15-frame window (causal: true for a past-only window).
name: lstm
window: 15
