site_name: fishtrack
site_description: Kinematics of swimming fish and fish-like robots from top-view video
docs_dir: docs

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - search.highlight
    - content.code.copy
  palette:
    - media: "(prefers-color-scheme: light)"
      scheme: default
      primary: indigo
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      primary: indigo
      toggle:
        icon: material/brightness-4
        name: Light mode

# Scripts that make the screenshots live beside them; they are not pages.
exclude_docs: |
  /make_screenshots.py
  /picker/make_screenshots.py

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Reference:
      - Command line: cli.md
      - Python API: api.md
      - Conventions: conventions.md
      - Output files: outputs.md
      - Points file formats: formats.md
  - Method:
      - Video input: video.md
      - LoG edges: edges.md
      - Tracking: tracking.md
      - Point picker: picker.md
      - Kinematics: kinematics.md
      - The model: model.md
      - Reports: reports.md
      - Batch runs: batch.md
      - Synthetic videos: synth.md
  - Figures:
      - Accuracy: accuracy.md
      - Speed: speed.md
      - Reliability: reliability.md
  - Departures from 2007: departures.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
