# Local CSV logs in the run dir (nothing leaves the machine).
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: logs
  version: ""
