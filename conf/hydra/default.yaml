run:
  dir: outputs/${task_name}/${now:%Y-%m-%d}_${now:%H-%M-%S}
sweep:
  dir: multirun/${task_name}/${now:%Y-%m-%d}_${now:%H-%M-%S}
  subdir: ${hydra.job.num}   # each job's overrides are in <subdir>/.hydra/overrides.yaml
job:
  chdir: false
