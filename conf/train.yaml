# forcevision training entry point: `python -m forcevision experiment=<name> [overrides]`.
# Groups compose the run; experiments are small `_global_` diffs over these defaults.
defaults:
  - _self_
  - data: synthetic_liver
  - model: rpctcn
  - optim: adam
  - trainer: default
  - logger: csv
  - callbacks: default
  - paths: default
  - hydra: default
  - protocol: default   # protocol=paper reproduces the reference training and split
  - experiment: null
  - debug: null

task_name: train
seed: 0
# staged: frozen encoders run once per frame into a feature cache, then the head trains on it;
# end_to_end: windows of raw frames go through the encoders at every step (trainable encoders).
train_mode: staged
loss: mse            # mse | l1 | huber
normalise_target: true
# evaluate the best checkpoint on val and test after fitting
test: true

plugins:
  dirs: []           # extra plugin folders (the cwd's plugins/ and $FORCEVISION_PLUGIN_PATH are always searched)

extract:             # staged feature extraction
  batch_size: 8
  precision: bf16    # 32 | bf16 (autocast; frozen features only)
  device: auto       # auto | cpu | cuda
  num_workers: 0
  cache: true        # keep per-frame features in paths.cache_dir, keyed by encoder config + weights hash

metrics:
  bin_width: 20.0    # newtons, per-bin error over |force| as the paper's Fig. 6
