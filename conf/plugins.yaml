# usage: python -m forcevision plugins [json=true] [plugins.dirs=[DIR,…]]
# List every registered component (encoders, fusion ops, temporal heads) with its origin (module and
# distribution) and signature, and the plugins that failed to load.
defaults:
  - override hydra/job_logging: stdout   # log to the console only: the listing writes no file
  - _self_

json: false          # true → machine-readable JSON on stdout: {"components": …, "failed_plugins": …}
plugins:
  dirs: []           # extra plugin folders (the cwd's plugins/ and $FORCEVISION_PLUGIN_PATH are always searched)

hydra:
  run:
    dir: .           # the listing writes nothing, so it makes no run folder (Hydra creates hydra.run.dir)
  output_subdir: null  # no .hydra folder
  job:
    name: plugins
    chdir: false
  help:
    template: ${forcevision.help:plugins}
