# Reference documentation: `make docs` (mkdocs build --strict --site-dir build/site).
# API pages are rendered from the numpy docstrings by mkdocstrings; docs/hooks.py adds
# the validation notebooks, README.md and the CLI help (see its docstring).
site_name: raypath
site_description: Radio and optical-wireless propagation simulator
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false
validation:              # a broken link or README anchor is a warning, so it fails the build
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  hooks.py
  gallery/make.sh

theme:
  name: material
  font: false            # system fonts: the site needs nothing from the network
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy

hooks:
  - docs/hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [build/docs-src]   # made by docs/hooks.py: the import layout as links
          options:
            extensions:
              - docs/hooks.py:NumpyProse
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_object_full_path: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            heading_level: 2
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      include_source: true
      cache: false

nav:
  - Home: index.md
  - API:
      - Scenes, devices, materials: api/scenes.md
      - Radio paths: api/paths.md
      - Coverage maps: api/coverage.md
      - Wideband channels: api/wideband.md
      - Tunnels: api/tunnels.md
      - Optical wireless: api/optics.md
      - Planner and accuracy: api/planner.md
      - Errors: api/errors.md
  - CLI: cli.md
  - Notebooks: notebooks.md
  - README: readme.md
