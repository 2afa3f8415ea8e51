site_name: ridelab
site_description: Design and judge active vehicle suspensions — exact statistics, estimation, predictive control.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
nav:
  - Home: index.md
  - Tutorials:
      - Reproduce the paper in five minutes: tutorials/paper.md
  - How-to guides:
      - Constrained MPC with preview: how-to/mpc.md
  - Reference:
      - Command line: reference/cli.md
      - Scenario file: reference/scenario.md
      - "API: predictive control": reference/api-mpc.md
  - Explanation:
      - Predictive control and its solver: explanation/mpc.md
