# TensorBoard event files in the run dir (local files only; needs the tensorboard package: pip install tensorboard).
# Gets the training scalars and, at the end of the run, the figures, the results table (text tab: the model
# beside the median and nearest_frame baselines) and its numbers as results/<split>/<predictor>/<key>.
# `tensorboard --logdir <run dir>/tensorboard` shows them.
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
  default_hp_metric: false   # no placeholder hp_metric scalar
