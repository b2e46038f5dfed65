# The documentation site: `make docs` (or `mkdocs build --strict`) → .cache/site; `mkdocs serve` to preview.
# The configuration reference and the experiments page are generated from the code at build time
# (forcevision/reference.py, through the hook below), so they cannot drift from the registries and conf/.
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
  - forcevision/docsite.py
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
      - Concepts (the data flow): architecture.md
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
      - Performance: performance.md
  - Extending and scaling:
      - Plugins: plugins.md
      - Sweeps: sweeps.md
      - Scale-out: scale-out.md
  - Reliability: reliability.md
