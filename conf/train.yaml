# usage: python -m forcevision [experiment=NAME] [group=option …] [key=value …]
#    or: python -m forcevision -m experiment=NAME seed=0,1,2      (a Hydra multirun: a sweep)
# Train and evaluate one composition: the groups compose the run, an experiment is a named study (a small
# `_global_` diff over these defaults); the specimen is chosen with data=.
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
  - hparams_search: null   # hparams_search=optuna: a search over head and optimiser settings (docs/sweeps.md)
  - debug: null

task_name: train
# progress bars (training, synthesis, feature caching, fine-tuning) are drawn on a terminal only;
# quiet: true (or FORCEVISION_QUIET=1) turns them off for CI logs; the final summary is still printed
quiet: false
seed: 0
# initialises randomly initialised (non-pretrained) encoders; null → seed. A fixed value keeps one backbone
# across a seed sweep (as pretrained weights would): seeds then vary the head, and the feature cache is shared
encoder_seed: null
# staged: frozen encoders run once per frame into a feature cache, then the head trains on it;
# end_to_end: windows of raw frames go through the encoders at every step (trainable encoders).
train_mode: staged
loss: mse            # mse | l1 | huber
# keeps large presses from being traded away: none | magnitude (w = 1 + |F| / loss_weight_scale)
# | inverse_bin (w ∝ 1 / training count of the |F| bin, bins of metrics.bin_width, mean 1, capped at 10)
loss_weighting: none
loss_weight_scale: 20.0   # newtons, for loss_weighting=magnitude
# deep ensembles (model.members > 1): each member trains on its own Poisson(1) bootstrap of the training windows,
# resampled in blocks of this many consecutive frames of each recording (bagging; forcevision/lit/bootstrap.py);
# null → the members share every batch and differ only in their initial weights
member_bootstrap: null
normalise_target: true
# a NaN or Inf in a frame, target, cached feature or the training loss: stop (an error naming the recording and
# frame, or the batch and step) | skip (drop the windows that read it, skip the step; counted in metrics.json)
on_nan: stop
# what the train function returns to Hydra (a sweeper minimises it): a validation metric, val/<key>;
# test metrics are refused, so a sweep never selects on the test split
optimized_metric: val/mae
# crash safety: every epoch leaves <run dir>/checkpoints/last.ckpt (with the RNG state, so a resumed run ends
# as an uninterrupted one would). Re-running in the same run dir (hydra.run.dir=<dir>) resumes from it.
ckpt_path: null      # resume from a checkpoint: a file, or `last` (this run dir's checkpoints/last.ckpt)
resume: auto         # auto: resume from the run dir's last.ckpt when an interrupted run left one; never: afresh
# start from another run's weights (sim-to-real: pretrain on the synthetic benchmark, fine-tune on a recording):
# init_parts of that checkpoint (matched by slot and registry name, shapes checked) replace the random ones
# before any feature is extracted; init_freeze of them stay as loaded. Standardisers and target scaling are
# the new data's. forcevision/runner/init_from.py
init_from: null      # a .ckpt of the same composition (checkpoints/best.ckpt of a run); null → random/pretrained
init_parts: [encoders, fusion, temporal]
init_freeze: []      # e.g. [encoders] or [encoders, fusion]: trained no further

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
  augment:           # an image slot's training frames only (forcevision.data.augment): factors 1 ± each, a shift
    brightness: 0.2  # of at most shift_px pixels (edges replicated); no scale, rotation or crop (they change the
    contrast: 0.2    # size of the dent the force is read from); rgb_change gets one jitter and shift for both
    saturation: 0.2  # halves. All 0: no augmentation
    shift_px: 4

extract:             # staged feature extraction
  batch_size: 8
  precision: "32"   # auto | 32 | bf16 (autocast). bf16 keeps about 3 significant digits, coarser than the frame-to-frame
                     # change of random PointNet features, so it is an opt-in for pretrained image encoders;
                     # auto: bf16 where the device computes it natively (AMX / AVX-512-bf16 CPUs, bf16 GPUs), else
                     # 32. The default stays 32 so that a run gives the same numbers on every CPU (auto would make
                     # the features, hence the results, depend on the machine); the checkpoint and the cache key
                     # record the resolved precision and forcevision.cli.eval / inference reuse it.
                     # int8: the image encoders (rgb, rgb_change) as static int8 onnxruntime graphs calibrated on 32
                     # training frames (forcevision.inference.int8; the onnx extra), the other encoders in 32
  device: auto       # auto | cpu | cuda
  num_workers: 0
  cache: true        # keep per-frame features in paths.cache_dir, keyed by encoder config + weights hash

metrics:
  bin_width: 20.0    # newtons, per-bin error over |force| as the paper's Fig. 6
  angle_above_n: 10.0  # model.target=xyz: the force direction's error is scored where the reference |F| exceeds it

model:               # (the model group fills encoders, fusion, temporal)
  # what the head gives besides the force: none | gaussian (a second head of the same kind gives σ, Gaussian
  # NLL) | quantile (two more heads give the quantiles' levels, pinball loss). Any head, plugins' too.
  uncertainty: none
  quantiles: [0.05, 0.95]
  # the force axes predicted: z (the recordings' force axis) | xyz (one more head of the same kind per tangential
  # axis; metrics.json gains per-axis errors, |F| error and the angle error above metrics.angle_above_n)
  target: z
  # a deep ensemble: this many (fusion, temporal head) pairs over the same encoders, each its own initial
  # weights and its own loss; the force is their mean (streaming and export see one model). Staged runs only.
  members: 1

intervals:           # split-conformal prediction intervals, calibrated on the val split (forcevision/evaluation/intervals.py)
  coverage: 0.9      # nominal share of frames inside; null → none. Wraps any head: ŷ ± q, or scaled by its σ
                     # (uncertainty=gaussian), or around its quantiles (uncertainty=quantile)
  scale: mondrian    # a point head's interval: mondrian (ŷ ± q_bin: one threshold per bin of |ŷ|, so the
                     # frames in contact get a threshold of their own, not one shared with the frames at rest)
                     # | magnitude (ŷ ± q (1 + |ŷ| / s0), s0 = the training forces' std: errors grow with the
                     # force) | none (ŷ ± q)
  bins: null         # mondrian: |ŷ| bin edges (N); null → one edge, the rest / contact split of the
                     # training forces (Otsu on log(1 + |F|), forcevision/evaluation/intervals.py: otsu_edge)
  calibrate_on: val  # val: the val split. Where val also picks the checkpoint and stops training (the
                     # default callbacks), its residuals are the smallest of the epochs' and the intervals a
                     # little optimistic; experiment=calibration_liver selects nothing on val instead
                     # | calib: the calib split that data.split.calibration holds out of the end of every val
                     # block, frames no selection saw (fewer calibration frames than val) | crossfit: the calib
                     # split (else val) pooled with the training split's out-of-fold residuals, from `folds`
                     # head-only models, each trained without one contiguous block of every recording (staged
                     # runs only; folds + 1 head trainings; forcevision/runner/crossfit.py)
  folds: 5           # crossfit: blocks per recording (>= 2)

alarm:               # excess-force alarms evaluated as events (forcevision/evaluation/alarms.py; metrics.json: alarm)
  threshold: 20.0    # newtons on |F|, or a fraction of the training max as "0.3max"
  min_frames: 2      # a predicted excess must last this many frames to raise an alarm (debounce)
  merge_gap: 2       # predicted episodes at most this many frames apart are one alarm
  tolerance: 0       # frames an alarm may precede or follow a true episode and still count as its detection

report:              # errors by condition (forcevision/evaluation/breakdown.py; metrics.json: breakdown)
  conditions: [view, specimen, tool]   # recording meta keys to break down by (those whose value varies)
  contact_n: 2.0     # |F| below this is rest; above it a frame is loading (|F| rising) or unloading
  phase_frames: 2    # frames each side for the rising/falling test

hydra:
  help:
    template: ${forcevision.help:train}
