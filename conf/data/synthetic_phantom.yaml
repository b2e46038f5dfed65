# Built-in synthetic benchmark (procedural stand-in), phantom preset. Give data.root= for a real recording.
root: null           # a recording folder (or a folder of recordings); null → generate the synthetic one
format: auto         # auto | store | gao2018 | synthetic
synthetic:
  preset: phantom
  n_recordings: 3
  frames: 300
  seed: 0
split:
  method: blocked    # blocked (contiguous train | gap | val | gap | test) | random (the paper's protocol)
                     # | by_recording (hold out named recordings) | by_meta (hold out by a Recording.meta value)
  fractions: [0.7, 0.1, 0.2]  # by_recording/by_meta: only train:val matters, for the val block (see below)
  seed: 0
  gap: null          # targets dropped between blocks; null → one window
  # by_recording: test = these recording names, or leave_out = one index or name (leave-one-recording-out);
  # val = these names, else the last block of every training recording (after a gap), never test data
  test: null         # e.g. [standin-<preset>-0-2]
  val: null          # e.g. [standin-<preset>-0-1]; null → last block of each training recording
  leave_out: null    # e.g. 2 or standin-<preset>-0-2
  # by_meta: hold out every recording whose meta[key] is in test_values (and val_values → val)
  key: null          # e.g. view, specimen, preset
  test_values: null  # e.g. [2]
  val_values: null   # e.g. [1]; null → last block of each training recording
margin: 7            # edge frames never used as targets, so every head is scored on the same frames
points:
  n: 2048
  sampling: stride   # stride (reference) | random | farthest (farthest-point, from the first valid point)
  centring: reference  # reference (fixed constants) | per_frame (the paper's equations)
batch_size: 32
num_workers: 0
