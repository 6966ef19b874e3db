site_name: signal_marl
site_description: Signalised road intersections as PettingZoo reinforcement-learning agents over SUMO
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The environment: environment.md
  - Gymnasium, TorchRL and friends: ecosystem.md
  - Scenarios: scenarios.md
  - Your own network: own-network.md
  - Detector faults: faults.md
  - Baselines: baselines.md
  - Evaluation and figures: evaluation.md
  - Seeing the traffic: seeing.md
  - Training: training.md
  - Results: results.md
  - Benchmarks: benchmarks.md
  - API reference:
      - Environment: reference/environment.md
      - Scenarios and registry: reference/registry.md
      - Signals and detectors: reference/signals.md
      - Observations and rewards: reference/rewards.md
      - Controllers: reference/controllers.md
      - Evaluation: reference/evaluation.md
      - Training: reference/training.md
      - Command line: reference/cli.md
      - Errors: reference/errors.md
  - Changelog: changelog.md

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

validation:
  anchors: warn
  unrecognized_links: warn
