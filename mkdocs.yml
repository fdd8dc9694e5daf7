site_name: twinbench
site_description: Digital twins under uncertainty — the paper's MDTS benchmarked against Kalman baselines
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Getting started: index.md
  - Using twinbench: usage.md
  - Concepts: concepts.md
  - Worked examples: examples.md
  - Experiment files: experiments.md
  - Tuning the baselines: tuning.md
  - Results folders and their columns: results.md
  - Recordings, calibration and replay: data.md
  - More plants: plants.md
  - The paper's figures: figures.md
  - Findings: findings.md
  - Deviations from the paper: deviations.md
  - Performance: performance.md
  - Plug-ins: plugins.md
  - Architecture: architecture.md
  - Python API and reference: api.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  links:
    not_found: warn
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - autorefs
  - mkdocstrings:
      handlers:
        python:
          paths: [src, .]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
