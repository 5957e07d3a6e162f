site_name: rlmpc
site_description: Robust Laguerre tube MPC for differential-drive robots whose wheels slip
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - toc.follow
    - search.suggest
    - content.code.copy

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Scenario files: scenarios.md
      - Trajectories: trajectories.md
      - Off the model: off-model.md
      - Monte Carlo campaigns: campaigns.md
      - ROS 2: ros2.md
      - Gymnasium: gymnasium.md
      - On a microcontroller: microcontroller.md
  - The method and its evidence:
      - The paper's experiment: paper-experiment.md
      - The paper's equations in the code: equations.md
      - Where the paper is wrong or silent: paper-notes.md
      - Guarantees and what is measured: guarantees.md
      - Certified on the robot: certified.md
      - Certified where robots slip: certified-frontier.md
      - Benchmarks: benchmarks.md
      - Limitations: limitations.md
  - Reference:
      - Command line: cli.md
      - Scenario keys: scenario-reference.md
      - API:
          - Overview: api/index.md
          - Model: api/model.md
          - Sets: api/sets.md
          - Control: api/control.md
          - Studies: api/studies.md
          - Robots: api/robots.md
          - ROS 2: api/ros.md
          - Gymnasium: api/gym.md
          - Export: api/export.md
          - Benchmark: api/bench.md
          - Errors, limits, kernels: api/errors.md
  - Development: development.md

# Generated pages (CLI and scenario references) and the rendering of docstrings' roles;
# the math as MathML, converted when the site is built (no script, no network).
hooks:
  - docs/hooks/generate.py
  - docs/hooks/mathml.py
exclude_docs: |
  hooks/
  scripts/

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
          paths: [src]
          options:
            docstring_style: google
            # Args entries may name several parameters at once ("q, r, p: weights"), as the
            # code's docstrings do; griffe would take each group for an unknown parameter.
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            # signatures on their own lines, formatted by ruff (the docs extra) to the width
            # of the content column
            separate_signature: true
            line_length: 80
            show_if_no_docstring: false
            show_submodules: false

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  # math as \( ... \) inline and $$ ... $$ blocks (the docstrings' ".. math::" directives
  # are rewritten into these by docs/hooks/mathml.py); left as LaTeX for the hook to convert
  - pymdownx.arithmatex:
      generic: true
      inline_syntax: [round]
      block_syntax: [dollar, square]
