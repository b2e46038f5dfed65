# Weights & Biases, offline: the run is written under <run dir>/wandb/offline-run-* and never synced (surgical
# video and forces stay on the machine). Only if you choose to: logger.wandb.offline=false, or `wandb sync` later.
# Gets the training scalars and, at the end of the run, the figures, the results table (wandb.Table "results":
# the model beside the median and nearest_frame baselines) and its numbers (run summary, results/...).
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: forcevision
  name: ${task_name}
  offline: true
  log_model: false   # checkpoints are not uploaded as artifacts
