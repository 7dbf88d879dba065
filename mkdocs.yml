site_name: silkflame_warp
site_description: Real-time, art-directable mass-spring ("silk torch") flames in NVIDIA Warp, exported to USD
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks.py
  blender_render.py
hooks:
  - docs/hooks.py

theme:
  name: material
  font: false          # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - The model: model.md
  - Scene files: scene-files.md
  - Directing the fire: directing.md
  - Command line: cli.md
  - Output in a DCC: dcc.md
  - From a layout: layout.md
  - Opening the USD: usd.md
  - Interactive viewer: viewer.md
  - Step variants: step-variants.md
  - Flipbooks: flipbooks.md
  - Farming: farm.md
  - Benchmarks: benchmarks.md
  - Reliability: reliability.md
  - API reference: api.md
  - Development: development.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false   # the types are in the signatures
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true
            filters: ["!^_"]
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
