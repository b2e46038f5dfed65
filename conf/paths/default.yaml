root_dir: ${hydra:runtime.cwd}
output_dir: ${hydra:runtime.output_dir}
cache_dir: ${paths.root_dir}/.cache/forcevision
