# usage: python -m forcevision predict ckpt_path=FILE source=PATH [out=DIR] [threshold_n=N] [key=value …]
# Predict tool–tissue force with a trained checkpoint on new data, force sensor or not (docs/evaluation.md).
# SOURCE: a video file (RGB; optional depth=DIR of 16-bit PNGs), a folder of PNG/JPG frames (sorted by name),
# or a recording: a store, a gao2018 folder, a folder- or video-format recording, or a folder of them.
# Writes predictions.csv (one row per frame), force_over_time.png and overlay.mp4 to OUT; metrics.json too
# where SOURCE has forces. A checkpoint whose encoders need an input SOURCE lacks (depth, state) is refused.
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: predict
ckpt_path: ???       # the checkpoint, e.g. <run>/checkpoints/best.ckpt; it alone rebuilds the model
source: ???          # video file (.mp4, .avi, …) | folder of PNG/JPG frames | recording folder | store
out: null            # folder for the outputs; null → the run dir (hydra.run.dir)
recording: null      # a source holding several recordings: the name of the one to predict
depth: null          # video / frame folder: a folder of 16-bit depth PNGs, one per frame, sorted by name
camera: null         # with depth: camera.json (fx, fy, cx, cy, depth_scale); null → depth's or its parent's
fps: null            # video: its frame rate where the container's is wrong; frame folder: null → 30
threshold_n: null    # excess-force alarm (N): |force| at or above it turns the overlay's bar red; null → none
max_force_n: null    # the overlay bar's and trace's full scale (N); null → the checkpoint's training max |F|
trace_s: 5.0         # seconds of force history in the overlay's scrolling trace
overlay: true        # write overlay.mp4 (a MJPG overlay.avi where the mp4 writer cannot open); false: skip it
extract:             # each frame is encoded once
  batch_size: 8
  precision: null    # null → the precision the checkpoint was trained with (its features); auto | 32 | bf16 | int8
  device: auto       # auto | cpu | cuda; the head runs there too
  num_workers: 0
metrics:             # sources with forces only (metrics.json, scored like forcevision.cli.eval)
  bin_width: null    # null → the checkpoint's
plugins:
  dirs: []           # plugin folders whose components the checkpoint uses

hydra:
  run:               # the outputs go here unless out= is given
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/predict/${now:%Y-%m-%d}_${now:%H-%M-%S}
  job:
    name: predict
  help:
    template: ${forcevision.help:predict}
# progress bars are drawn on a terminal only; quiet: true (or FORCEVISION_QUIET=1) turns them off, the summary stays
quiet: false
