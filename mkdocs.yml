site_name: gazelayer
site_description: >-
  A reference implementation of gaze-contingent layered optical see-through displays with a
  confidence-driven view volume.
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false
# the hook is the site's code, not a page
exclude_docs: |
  _hooks/
hooks:
  - docs/_hooks/rst_roles.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            # Types live in the signatures, and several parameters share one entry ("front, back:"),
            # so those two warnings are off; every other docstring warning fails the strict build
            # (`warnings: false` here would silence them all).
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_root_heading: false
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Manual:
      - manual/index.md
      - The command line: manual/command-line.md
      - Limits and failures: manual/limits.md
      - Optics: manual/optics.md
      - Focus interval, view volume and mode: manual/focus.md
      - Fusion strategies: manual/fusion.md
      - Scenes and focal stacks: manual/scenes.md
      - The two-layer display and the demo: manual/display.md
      - Panel-aligned decomposition: manual/panel-aligned.md
      - Alignment and calibration: manual/alignment.md
      - Runtime and eye trackers: manual/runtime.md
      - The web viewer: manual/web-viewer.md
  - Design: design.md
  - Evaluation:
      - evaluation/index.md
      - Certified evaluation: evaluation/certification.md
      - The fixation study: evaluation/fixations.md
  - Performance:
      - performance/index.md
      - Time to target: performance/time-to-target.md
      - The accurate eye's passes: performance/accurate-eye.md
      - The stages: performance/stages.md
      - Operators built once, time to quality: performance/paid.md
      - The static light field's wide volume: performance/static-light-field.md
  - API reference:
      - api/index.md
      - Foundations: api/base.md
      - inputs: api/inputs.md
      - optics: api/optics.md
      - cost: api/cost.md
      - time_cost: api/time_cost.md
      - tracking: api/tracking.md
      - scene: api/scene.md
      - focus: api/focus.md
      - render: api/render.md
      - fusion: api/fusion.md
      - layers: api/layers.md
      - align: api/align.md
      - metrics: api/metrics.md
      - hardware: api/hardware.md
      - panel_aligned: api/panel_aligned.md
      - decompose: api/decompose.md
      - certify: api/certify.md
      - decide: api/decide.md
      - planner: api/planner.md
      - displays: api/displays.md
      - calibrate: api/calibrate.md
      - runtime: api/runtime.md
      - evaluate: api/evaluate.md
      - bench: api/bench.md
      - web: api/web.md
  - Changelog: changelog.md
