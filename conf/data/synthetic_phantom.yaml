# Built-in synthetic benchmark (procedural stand-in), phantom preset. Give data.root= for a real recording.
root: null           # a recording folder (or a folder of recordings); null → generate the synthetic one
format: auto         # auto | gao2018 | synthetic
synthetic:
  preset: phantom
  n_recordings: 3
  frames: 300
  seed: 0
split:
  method: blocked    # blocked (contiguous train | gap | val | gap | test) | random (the paper's protocol)
  fractions: [0.7, 0.1, 0.2]
  seed: 0
  gap: null          # targets dropped between blocks; null → one window
margin: 7            # edge frames never used as targets, so every head is scored on the same frames
points:
  n: 2048
  sampling: stride   # stride (reference) | random
  centring: reference  # reference (fixed constants) | per_frame (the paper's equations)
batch_size: 32
num_workers: 0
