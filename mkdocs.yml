site_name: postcrash
site_description: Post-collision recovery of a vehicle inside SUMO or highway-env, with the generalized single-track model
repo_name: postcrash
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    scheme: default
    primary: indigo

hooks:
  - docs/hooks.py

extra_css:
  - stylesheets/extra.css

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [plugin]
          options:
            docstring_style: google
            docstring_options:
              returns_multiple_items: false
            show_root_heading: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

exclude_docs: |
  hooks.py

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  # The Diátaxis split: a tutorial, a page a task, the physics explained, the reference.
  - Home: index.md
  - Tutorial:
      - Getting started: getting-started.md
  - How-to guides:
      - Scenarios: scenarios.md
      - SUMO: sumo.md
      - highway-env: highway.md
      - Controllers: controllers.md
      - Tyres and actuator limits: tyres.md
      - Impacts and multiple-event crashes: impacts.md
      - Batch and Dask: batch.md
      - Troubleshooting: troubleshooting.md
  - Explanation:
      - The physics: physics.md
  - Reference:
      - Outputs: outputs.md
      - Scenario keys: reference/scenario-keys.md
      - Experiment keys: reference/experiment-keys.md
      - Python API: reference/api.md
  - Development: development.md
