# The reference TCN: Linear → valid Conv k=7,3,3 (BN, ReLU) → flatten → Linear → Linear; centred window.
name: tcn
window: 15
