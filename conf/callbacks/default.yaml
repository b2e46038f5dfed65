model_checkpoint:
  _target_: forcevision.lit.checkpointing.AtomicModelCheckpoint   # ModelCheckpoint, files replaced atomically
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/mae
  mode: min
  save_top_k: 1
  save_last: true   # checkpoints/last.ckpt after every epoch: what a crashed run resumes from
  auto_insert_metric_name: false
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/mae
  mode: min
  patience: 15
learning_curves:
  _target_: forcevision.lit.callbacks.LearningCurves
  dirpath: ${paths.output_dir}
  score_splits: []   # extra splits scored every epoch, opt-in (e.g. [test] for the paper's Fig. 5C/D);
                     # train and val MAE are always kept. Model selection uses val only
random_state:
  _target_: forcevision.lit.callbacks.RandomState   # RNG state in every checkpoint, restored on resume
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar   # batches done/total, elapsed • ETA, speed, loss;
                     # drawn on a terminal only, off with quiet=true or FORCEVISION_QUIET=1 (forcevision.utils.progress)
