_target_: lightning.pytorch.Trainer
accelerator: auto    # uses a GPU where there is one
devices: auto
max_epochs: 40
precision: 32-true
log_every_n_steps: 5
default_root_dir: ${paths.output_dir}
enable_model_summary: false
deterministic: false
fast_dev_run: false
