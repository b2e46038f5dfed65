# Built-in synthetic benchmark (forcevision.synth, see docs/synthetic.md). Give data.root= for a real recording.
# synthetic_liver / synthetic_phantom pick the preset; the presets (forcevision/synth/presets.py) own the
# per-tissue values. data.margin (optional, default 0) is documented in forcevision/lit/datamodule.py.
defaults:
  - /synthetic@synthetic: benchmark   # data.synthetic: the generator's options (conf/synthetic/benchmark.yaml)
  - _self_

root: null           # a recording folder (or a folder of recordings); null → generate the synthetic one
format: auto         # auto | store | gao2018 | synthetic
split:
  method: blocked    # blocked (contiguous train | gap | val | gap | test) | random (the paper's protocol)
                     # | by_recording (hold out named recordings) | by_meta (hold out by a Recording.meta value)
  fractions: [0.7, 0.1, 0.2]  # by_recording/by_meta: only train:val matters, for the val block (see below)
  seed: 0
  gap: null          # targets dropped between blocks; null → max(window - 1, 2 * data.margin)
  held_out: null     # blocked: whole recordings added to test, N (the last N) or names; null → none
  train_presses: null  # blocked: keep only each training block's last N presses (a learning curve); null → all
  press_contact: 3.0   # N: |F| above which a frame is in a press (train_presses)
  # a share of the end of every val block (per recording) held out as the calib split, which no checkpoint
  # selection or early stopping sees, for intervals.calibrate_on=calib (e.g. 0.5); 0 → none
  calibration: 0.0
  # by_recording: test = these recording names, or leave_out = one index or name (leave-one-recording-out);
  # val = these names, else the last block of every training recording (after a gap), never test data
  test: null         # e.g. [synth-<preset>-0-2]
  val: null          # e.g. [synth-<preset>-0-1]; null → last block of each training recording
  leave_out: null    # e.g. 2 or synth-<preset>-0-2
  # by_meta: hold out every recording whose meta[key] is in test_values (and val_values → val)
  key: null          # e.g. view, specimen, preset
  test_values: null  # e.g. [2]
  val_values: null   # e.g. [1]; null → last block of each training recording
points:
  n: 2048
  sampling: stride   # stride (reference) | random | farthest (farthest-point, from the first valid point)
  centring: reference  # reference (fixed constants) | per_frame (the paper's equations)
# whole depth frames that jump away from their neighbours (another registration or exposure; 48 of the real
# sample's 700): more than min_fraction of the pixels off the per-pixel median of window frames each side by
# threshold_mm. Counted always (metrics.json: depth_glitches); action: keep | repair (nearest good frame's depth)
depth_glitches: {action: keep, threshold_mm: 10.0, window: 15, min_fraction: 0.5}
batch_size: 32
clip_centres: 16     # train_mode=end_to_end: target frames per clip (a clip encodes centres + window - 1 frames once)
num_workers: 0
