# SLURM through submitit with forcevision's defaults: per job one node, one task, one GPU, 8 CPUs, 32 GB,
# four hours. Needs the `sweeps` extra; see docs/sweeps.md.

# `python -m forcevision -m hydra/launcher=slurm ...` submits one array per multirun (one task per job; an
# Optuna search submits each batch of n_jobs trials) and waits for the results. The stock
# `hydra/launcher=submitit_slurm` composes too, with the plugin's own defaults (60 min, no GPU or CPU
# request). Any key of the plugin's SlurmQueueConf can be overridden, e.g. hydra.launcher.partition=gpu.
defaults:
  - submitit_slurm
  - _self_

partition: null        # null: the cluster's default partition; hydra.launcher.partition=<yours>
account: null          # hydra.launcher.account=<project> where the cluster bills by account
timeout_min: 240       # minutes per job; SLURM ends it after that
nodes: 1
tasks_per_node: 1      # one process per GPU: for multi-GPU DDP set it to trainer.devices
gpus_per_node: 1
cpus_per_task: 8       # data loading workers (data.num_workers) and CPU-side feature extraction
mem_gb: 32             # per node
name: ${task_name}     # the job name squeue shows
# 0: a job that reaches its time limit is not resubmitted (submitit signals it signal_delay_s before).
# A resubmitted job re-runs in its own sweep subdir, where resume=auto continues from
# checkpoints/last.ckpt; max_num_timeout=<n> turns that on (not tried on a cluster here)
max_num_timeout: 0
signal_delay_s: 120
array_parallelism: 64  # jobs of one array running at once
setup: null            # shell lines run before srun, e.g. ['module load cuda', 'source .venv/bin/activate']
