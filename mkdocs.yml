site_name: jaxlattice
site_description: Differentiable lattice mechanics in JAX -- force chains, floor stress, continuum references, fits.
docs_dir: docs
site_dir: build/site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

exclude_docs: |
  _ext/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: !ENV [JAXLATTICE_DOCS_EXECUTE, true]
      allow_errors: false
      include_source: true
      cache: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_ext/griffe_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: false
            members_order: source
            heading_level: 2
            show_signature_annotations: false
            # signatures on their own line, formatted by ruff (in the [test] extra, which
            # .ci/run installs with [docs]) to the project's line length; without ruff
            # they stay as written (mkdocstrings says so once, in an info line)
            separate_signature: true
            line_length: 100
            merge_init_into_class: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Conventions: conventions.md
      - Scene files: scene-format.md
      - Network files: network-format.md
      - Solvers: solvers.md
      - Stress and force chains: fields.md
      - Continuum references: continuum.md
      - Fitting: fitting.md
      - Export: export.md
      - Scale: scale.md
  - The paper: paper.md
  - Writing the docs: contributing-docs.md
  - Tutorials:
      - tutorials/index.md
      - tutorials/01_force_chains_and_stress.ipynb
      - tutorials/02_micro_to_macro.ipynb
      - tutorials/03_anisotropy_and_layers.ipynb
      - tutorials/04_inverse_fitting.ipynb
      - tutorials/05_speed_accuracy.ipynb
      - tutorials/06_packings_3d.ipynb
  - API reference:
      - api/index.md
      - api/scene.md
      - api/network.md
      - api/energy.md
      - api/solvers.md
      - api/fields.md
      - api/continuum.md
      - api/fitting.md
      - api/plot.md
      - api/app.md
