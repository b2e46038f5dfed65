# @package _global_
# Optuna search (TPE, seeded) over head and optimiser settings, minimising the validation metric that the
# train function returns (`optimized_metric`). Needs the `sweeps` extra; see docs/sweeps.md.

#   pip install -e '.[sweeps]'
#   python -m forcevision experiment=rpctcn_liver hparams_search=optuna [hydra.sweeper.n_trials=40]
# Results: <sweep dir>/optimization_results.yaml (best_params, best_value) and one run folder per trial,
# <sweep dir>/<n>/ (metrics.json, .hydra/overrides.yaml). A test metric is refused as optimized_metric.
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: val/mae

hydra:
  mode: MULTIRUN   # the search is a multirun without `-m`
  sweeper:
    direction: minimize
    study_name: ${task_name}
    storage: null      # in memory; sqlite:///<file>.db keeps the study to resume or inspect it
    n_trials: 20
    n_jobs: 1          # trials launched at once (the basic launcher runs them one after another)
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234       # the same seed and search space propose the same trials
      n_startup_trials: 8   # random trials before TPE models the results
    # The search space, in Hydra's override syntax: interval → uniform, tag(log, interval) → log-uniform,
    # choice → categorical. The head keys are `++` (set or add): tcn.yaml and lstm.yaml do not write them,
    # and so best_params paste onto a plain run's command line as they are. model.temporal.hidden is the
    # hidden width of the tcn and lstm heads (an int); single_frame takes a list: fix the dimension on the
    # command line ('++model.temporal.hidden=[256]': a plain value for a search key takes it out of the
    # search). Change a range: 'hydra.sweeper.params={optim.lr:"tag(log, interval(1e-5, 1e-3))"}' (merged);
    # add one: a sweep override on the command line, e.g. 'model.temporal.window=choice(11,15)'.
    params:
      optim.lr: tag(log, interval(1.0e-4, 1.0e-2))
      optim.weight_decay: tag(log, interval(1.0e-6, 1.0e-2))
      ++model.temporal.dropout: interval(0.0, 0.5)
      ++model.temporal.hidden: choice(128, 256, 512)
