site_name: causalplan
site_description: LLM planning for object assembly and troubleshooting augmented with human causal models, with POMCP baselines
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Reproduce the paper's tables: tutorials/reproduce.md
      - Your own object: tutorials/own-object.md
      - A study on an API: api-study.md
      - A study on several machines: cluster.md
      - Plugins: plugins.md
  - How-to guides:
      - The command line: how-to/command-line.md
      - Causal models and grid axes: how-to/causal-models.md
      - LLM backends: how-to/llm-backends.md
      - PostgreSQL stores: how-to/stores.md
      - The authors' data and this machine: how-to/data-and-doctor.md
      - Gymnasium: how-to/gymnasium.md
      - Speed of the embedded model: how-to/throughput.md
      - Failure behaviour: how-to/failure-behaviour.md
      - Benchmarks: how-to/benchmarks.md
  - Reference:
      - Command line: reference/cli.md
      - Planners: reference/planners.md
      - LLM backends: reference/backends.md
      - Python API: reference/python-api.md
      - Object file: reference/object-file.md
      - Experiment config: reference/config.md
  - Design: design.md
  - Decisions: decisions.md

markdown_extensions:
  - attr_list
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - gen-files:
      scripts: [scripts/docs_reference.py]
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            members_order: source
            show_signature_annotations: true
            separate_signature: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
