site_name: sbi_churn
site_description: Predict human pass and churn rates of puzzle-game levels from AI gameplay, with honest uncertainty.
repo_url: https://github.com/sbi-churn/sbi_churn
docs_dir: docs
site_dir: site
strict: true
hooks:
  - docs/hooks.py
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - mkdocs-click
extra_javascript:
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - Pass and churn rates: concepts/rates.md
      - The AI players: concepts/players.md
      - The features: concepts/features.md
      - The three predictors: concepts/predictors.md
      - What the intervals mean: concepts/intervals.md
      - Misspecified test worlds: concepts/worlds.md
  - How-to:
      - Bring your own telemetry and AI runs: howto/own-data.md
      - Fit from a script: howto/fit-script.md
      - Predict new levels with intervals: howto/predict.md
      - Deciding which levels to fix: howto/review-levels.md
      - Read diagnostics and fix what they flag: howto/diagnostics.md
      - '"What if" level reordering': howto/what-if.md
      - Playtest on a Ray cluster: howto/ray.md
      - Train PPO: howto/train-ppo.md
      - Add a level: howto/add-level.md
  - Benchmark:
      - The virtual-human benchmark: benchmark/index.md
      - Data card: benchmark/data-card.md
      - The paper's results on it: results.md
  - Reference:
      - Table schemas: reference/tables.md
      - Command line: reference/cli.md
      - API: reference/api.md
      - API pages:
          - Tables and files: reference/api/tables.md
          - Features: reference/api/features.md
          - Predictors: reference/api/predictors.md
          - Population models: reference/api/population.md
          - Inference and diagnostics: reference/api/inference.md
          - Evaluation and forecast: reference/api/evaluation.md
          - Plots: reference/api/plots.md
          - Virtual-human benchmark: reference/api/benchmark.md
          - The game: reference/api/env.md
          - The AI players: reference/api/agents.md
          - Worker processes: reference/api/parallel.md
