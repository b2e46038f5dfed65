# usage: python -m forcevision ablation sweep=EXPERIMENT [key=value …] [-- TRAINING OVERRIDES …]
#    or: python -m forcevision ablation sweep_dir=DIR [split=test|val]   (rebuild the tables of a finished sweep)
# Ablation tables like the paper's Table 1: runs the multirun of forcevision.cli.train that an experiment
# declares (e.g. sweep=ablation_liver: 4 models × 3 seeds) with one data.margin for every job, so single-frame and
# windowed heads are scored on the same target frames; at its end results.md, results.csv and
# mae_against_epoch.png land in the sweep dir. Overrides after -- go to every training job as they are,
# sweeps included (e.g. -- debug=fast seed=0,1 logger=none).
sweep: null          # the experiment whose multirun to run (conf/experiment: ablation_*, hysteresis_*, …);
                     # null → only rebuild the tables of sweep_dir
sweep_dir: null      # where the jobs go (null → this run's folder, hydra.run.dir); sweep=null: the one to tabulate
split: test          # the split the tables report: test | val
margin: null         # data.margin of every job; null → the largest lookbehind or lookahead of the heads it trains
dry_run: false       # true → print the margin and the training command, and run nothing

hydra:
  run:               # with sweep=EXPERIMENT and sweep_dir=null this folder is the sweep: one sub-folder per job
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/ablation/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null  # no .hydra folder: every job keeps its own (its overrides name the margin)
  job:
    name: ablation
    chdir: false
  help:
    template: ${forcevision.help:ablation}
