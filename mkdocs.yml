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
  - How-to:
      - Bring your own tables: howto/own-data.md
  - Reference:
      - Table schemas: reference/tables.md
      - Command line: reference/cli.md
      - API: reference/api.md
