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
# initialises randomly initialised (non-pretrained) encoders; null → seed. A fixed value keeps one backbone
# across a seed sweep (as pretrained weights would): seeds then vary the head, and the feature cache is shared
encoder_seed: null
# staged: frozen encoders run once per frame into a feature cache, then the head trains on it;
# end_to_end: windows of raw frames go through the encoders at every step (trainable encoders).
train_mode: staged
loss: mse            # mse | l1 | huber
normalise_target: true
# evaluate the best checkpoint on val and test after fitting
test: true

plugins:
  dirs: []           # extra plugin folders (the cwd's plugins/ and $FORCEVISION_PLUGIN_PATH are always searched)

finetune:            # staged step (a): fine-tune encoders on per-frame force regression (training frames only,
                     # early stopping on val frames) before their features are cached; keyed by the new weights
  slots: []          # encoder slots to fine-tune, e.g. [points]; [] → the encoders stay as initialised/loaded
  epochs: 10
  lr: 1.0e-4
  weight_decay: 0.0
  patience: 3        # epochs without a better val MAE before stopping
  batch_size: 16

extract:             # staged feature extraction
  batch_size: 8
  precision: bf16    # 32 | bf16 (autocast; frozen features only)
  device: auto       # auto | cpu | cuda
  num_workers: 0
  cache: true        # keep per-frame features in paths.cache_dir, keyed by encoder config + weights hash

metrics:
  bin_width: 20.0    # newtons, per-bin error over |force| as the paper's Fig. 6
