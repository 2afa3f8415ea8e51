site_name: ridelab
site_description: Design and judge active vehicle suspensions — exact statistics, estimation, predictive control.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  font: false                 # (no fonts from the network: the site works offline)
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
            filters: public          # a module's public names are its __all__
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
nav:
  - Home: index.md
  - Tutorials:
      - Reproduce the paper in five minutes: tutorials/paper.md
      - Your own vehicle from a scenario file: tutorials/own-vehicle.md
      - From a test-drive log to states, road and parameters: tutorials/test-drive.md
      - The Python API: tutorials/python.md
      - The example scripts: tutorials/examples.md
  - How-to guides:
      - Constrained MPC with preview: how-to/mpc.md
      - Drive a measured road: how-to/measured-road.md
      - Tune the weights and choose the sensors: how-to/tune.md
      - Sweep on a Dask cluster: how-to/sweep.md
      - Recorded data, logs and road profiles: how-to/recorded-data.md
      - Identify a vehicle from its logs: how-to/identification.md
      - Deploy a controller and export it: how-to/deploy.md
      - Share results: how-to/share.md
      - Add a vehicle model or a controller kind: how-to/extend.md
  - Reference:
      - Command line: reference/cli.md
      - The commands at a glance: reference/command-overview.md
      - Scenario file: reference/scenario.md
      - An annotated scenario file: reference/scenario-example.md
      - Output files: reference/outputs.md
      - "API: the first calls": reference/api.md
      - "API: vehicle models": reference/api-models.md
      - "API: design and analysis": reference/api-design.md
      - "API: roads": reference/api-roads.md
      - "API: simulation and metrics": reference/api-simulation.md
      - "API: predictive control": reference/api-mpc.md
      - "API: recorded data": reference/api-recorded.md
      - "API: tuning, sweeps and robustness": reference/api-studies.md
      - "API: runs, files and figures": reference/api-outputs.md
  - Explanation:
      - The method: explanation/method.md
      - Loop transfer recovery and disk margins: explanation/margins.md
      - Vehicles, preview and roads: explanation/vehicles.md
      - Predictive control and its solver: explanation/mpc.md
      - What it finds on the paper scenario: explanation/results.md
      - The measured figures and how to reproduce them: explanation/figures.md
      - Tests, the compiled kernel and the benchmarks: explanation/kernel.md
