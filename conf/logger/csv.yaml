# The default: per-epoch scalars in <run dir>/logs/metrics.csv (local files only: nothing leaves the machine).
# The final results (the model beside the baselines) are in the run dir's metrics.json and the printed summary.
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: logs
  version: ""
