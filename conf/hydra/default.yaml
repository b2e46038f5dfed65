run:
  dir: outputs/${task_name}/${now:%Y-%m-%d}_${now:%H-%M-%S}
sweep:
  dir: multirun/${task_name}/${now:%Y-%m-%d}_${now:%H-%M-%S}
  subdir: ${hydra.job.num}   # each job's overrides are in <subdir>/.hydra/overrides.yaml
job:
  chdir: false
# every multirun (seeds, an ablation, a search) ends with results.md / results.csv in its sweep dir: each model's
# test MAE, % of max and r as mean ± std over its jobs, the baselines, and the intervals' coverage and width
callbacks:
  results_table:
    _target_: forcevision.runner.ablation.ResultsTable
