# The reference TCN over a causal 15-frame window: the 14 past frames and the target (lookahead 0), so a
# live stream's output for a frame waits for no future frame.
name: tcn
window: 15
causal: true
