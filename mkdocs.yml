site_name: offline-llmrl
site_description: RL driving agents whose reward is shaped by a local language model, offline.
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: indigo
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/cli_reference.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
nav:
  - Home: index.md
  - Quick start: quickstart.md
  - Concepts: concepts.md
  - Your own training loop: own-loop.md
  - Guides:
      - Backends and servers: backends.md
      - Rewards: rewards.md
      - The reward student: reward-student.md
      - Experiments and reports: experiments.md
      - Simulators (highway-env, EnvPool): simulators.md
      - Scaling out: scaling.md
      - The look-ahead and safety: safety.md
      - Fine-tuning: finetuning.md
  - Results: results.md
  - Reproduce the paper: reproduce.md
  - Reference:
      - CLI: cli.md
      - Python API: api.md
      - Code layout: architecture.md
