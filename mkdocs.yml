# The documentation site: `make docs` (or `mkdocs build --strict`) → .cache/site; `mkdocs serve` to preview.
# The configuration reference and the experiments page are generated from the code at build time
# (forcevision/docsite/reference.py, through the hook below), so they cannot drift from the registries and conf/.
site_name: forcevision
site_description: Learning to see forces in robotic surgery — train, evaluate and run force estimators from RGB-D video
site_dir: .cache/site
docs_dir: docs
strict: true
use_directory_urls: false
theme:
  name: material
  features: [navigation.sections, content.code.copy, search.highlight]
hooks:
  - forcevision/docsite/hook.py
markdown_extensions:
  - tables
  - admonition
  - toc: {permalink: true}
  - pymdownx.superfences
validation:            # strict mode turns each of these warnings into a build failure
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Get started:
      - Quickstart: quickstart.md
      - Architecture: architecture.md
  - Reference:
      - Components: components.md
      - Configuration: configuration.md
      - Data format: data-format.md
      - Evaluation: evaluation.md
      - Export: export.md
  - Benchmarks and results:
      - Synthetic benchmark: synthetic.md
      - Experiments: experiments.md
      - Results: results.md
      - Own recordings: own-recordings.md
      - Performance: performance.md
  - Notes (the dated record):
      - Index: notes/index.md
      - "Fine-tuning the image slot (2026-12-25)": notes/2026-12-25-image-slot-finetune.md
      - "The main job before its EMA (2026-12-24)": notes/2026-12-24-main-job-before-ema.md
      - "The package in layers (2026-12-24)": notes/2026-12-24-restructure.md
      - "Mondrian intervals become the default (2026-12-24)": notes/2026-12-24-mondrian-intervals.md
      - "Calibration frames that select nothing (2026-12-22)": notes/2026-12-22-calibration-selects-nothing.md
      - "The paper's ordering, checked by the ablation (2026-12-21)": notes/2026-12-21-paper-ordering.md
      - "Other draws of the benchmark (2026-12-21)": notes/2026-12-21-other-draws.md
      - "The main job over seeds (2026-12-15 to 2026-12-21)": notes/2026-12-21-main-job.md
      - "Deep ensembles and bagged members (2026-12-21)": notes/2026-12-21-ensembles-and-bagging.md
      - "Three-axis force (2026-12-15)": notes/2026-12-15-three-axis-force.md
      - "RPC-TCN Lite on the shared real sample (2026-12-15)": notes/2026-12-15-real-sample-rpctcn-lite.md
      - "The Lite0 ablation before issue 10 (2026-12-15)": notes/2026-12-15-lite-ablation.md
      - "Intervals, alarms and phases (2026-12-15)": notes/2026-12-15-intervals-alarms-phases.md
      - "The image against its rest state (2026-12-15)": notes/2026-12-15-image-change.md
      - "The deformation histogram (2026-12-15)": notes/2026-12-15-deformation-histogram.md
      - "Random backbones, bf16 features (2026-12-13)": notes/2026-12-13-random-backbones.md
  - Extending and scaling:
      - Plugins: plugins.md
      - Sweeps: sweeps.md
      - Scale-out: scale-out.md
  - Reliability: reliability.md
