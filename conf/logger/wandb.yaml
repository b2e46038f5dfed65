# Weights & Biases. Offline by default: surgical video is sensitive; set logger.wandb.offline=false to sync.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: forcevision
  name: ${task_name}
  offline: true
  log_model: false
