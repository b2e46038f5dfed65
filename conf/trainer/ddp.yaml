# Multi-process DDP through Lightning (docs/scale-out.md): one process per device, per node. Gradients are
# all-reduced; torchmetrics syncs the logged metrics. `python -m forcevision trainer=ddp` starts the local
# ranks itself (they re-run the command line in the same Hydra run dir); torchrun or SLURM's srun start
# them instead (then give every rank the same hydra.run.dir). On CPUs: trainer.accelerator=cpu
# trainer.devices=<processes> (the gloo backend). Each rank encodes its share of the feature cache
# (paths.cache_dir must be shared by all ranks: a shared file system across nodes); rank 0 alone evaluates,
# on one device, each test window once. data.batch_size is per rank: the global batch is
# devices × num_nodes × data.batch_size.
defaults:
  - default
  - _self_

strategy: ddp          # ddp_spawn: same metrics, but its ranks run only fit (the cache is not shared
                       # out) and logs/metrics.csv ends up empty (the first process's logger starts over)
devices: auto          # per node: every GPU there is (accelerator=cpu: give the number of processes)
num_nodes: 1           # Lightning reads MASTER_ADDR, MASTER_PORT, NODE_RANK (or torchrun's, SLURM's variables)
sync_batchnorm: false  # true on GPUs (CUDA only): BatchNorm statistics over the global batch, not per rank
use_distributed_sampler: true  # forcevision's loaders bring their own DDP samplers; others get Lightning's
