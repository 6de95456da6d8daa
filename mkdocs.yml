# The documentation site: `make docs` builds it into build/site, strict (a broken link, anchor or
# cross-reference fails the build), offline (no network at build time, none at view time).
site_name: ermrl
site_description: ERM replay and AN2N exploration on DDPG, TD3 and SAC, in JAX
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false  # the built site opens from the file system as well as from a server

theme:
  name: material
  font: false  # no Google Fonts: the site reads offline
  features: [navigation.sections, content.code.copy]

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null  # free prose, as the code's docstrings are written
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]

hooks:
  - tools/docs_hooks.py  # docs/cli.md, generated from the dataclasses the CLI is parsed from

nav:
  - Home: index.md
  - Using ermrl:
      - Training, sweeps, reports: usage.md
      - Command line reference: cli.md
      - Python API: api.md
      - Stable-Baselines3 and sbx: sb3.md
      - Your own algorithm or sampler: extending.md
  - The method:
      - ERM and AN2N as implemented: method.md
      - Decisions where the paper is silent: decisions.md
      - Algorithms: algorithms.md
      - Replay: replay.md
      - Exploration: exploration.md
  - Evidence:
      - Replication: replication.md
      - Ablation: ablation.md
      - Experiments: experiments.md
      - AN2N calibration: an2n-calibration.md
      - Benchmarks: benchmarks.md
      - Performance: performance.md
  - Inside:
      - Architecture: architecture.md
      - Reliability: reliability.md
