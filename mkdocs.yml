# The documentation site of DATR Tools: `make docs` (= `mkdocs build --strict`), output in site/.
# The docs tools are pinned at the end of environment.txt (# documentation site).
site_name: DATR Tools
site_description: Single-view 3D reconstruction and trait extraction of dormant apple trees
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    primary: green
    accent: light green

# The notebooks in notebooks/ are added to the site's files by this hook (they stay where the
# test suite runs them; nothing is copied into docs/).
hooks:
  - scripts/docs_hooks.py

validation:
  # Stricter than MkDocs' defaults: a link to a missing heading also fails `--strict`.
  anchors: warn
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  # Model cards are included from the files shipped beside the weights (one copy of the text).
  # base_path "." = the repository root (mkdocs runs from there); a missing file fails the build.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # Read the source of this checkout (not the installed copy of the package).
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            filters: ["!^_"]
            # Each API page names the package's modules one by one (docs/api/*.md; the hook
            # checks that none is missing): rendering a package with show_submodules would
            # document every name its __init__ re-exports twice, once there and once in its module.
            show_submodules: false
            show_root_heading: true
            heading_level: 2
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
  - mkdocs-jupyter:
      include: ["notebooks/*.ipynb"]
      execute: false
      # No cache folder in the repository: the six notebooks have no outputs and convert quickly.
      cache: false

nav:
  - Home: index.md
  - User guide:
      - Synthetic data: synthetic-data.md
      - Masking: masking.md
      - Reconstruction: reconstruction.md
      - Scale retrieval: scale.md
      - Skeleton & traits: traits.md
      - Export and spreadsheets: export.md
      - The whole pipeline: pipeline.md
      - Whole orchard rows: row.md
      - Evaluation: evaluation.md
      - Design decisions: design.md
  - File formats and conventions: formats.md
  - Architecture: architecture.md
  - API reference:
      - datr_tools.config: api/config.md
      - datr_tools.io: api/io.md
      - datr_tools.geometry: api/geometry.md
      - datr_tools.mask: api/mask.md
      - datr_tools.recon: api/recon.md
      - datr_tools.skeleton: api/skeleton.md
      - datr_tools.scale: api/scale.md
      - datr_tools.traits: api/traits.md
      - datr_tools.crown: api/crown.md
      - datr_tools.export: api/export.md
      - datr_tools.pipeline: api/pipeline.md
      - datr_tools.row: api/row.md
      - datr_tools.synth: api/synth.md
      - datr_tools.evaluate: api/evaluate.md
      - datr_tools.training: api/training.md
      - datr_tools.viz: api/viz.md
      - datr_tools.workshop: api/workshop.md
  - Notebooks:
      - notebooks.md
      - Workshop guide: workshop.md
      - 00 Synthetic orchard: notebooks/00_synthetic_orchard.ipynb
      - 01 Masking: notebooks/01_masking.ipynb
      - 02 Single-view reconstruction: notebooks/02_single_view_reconstruction.ipynb
      - 03 Scale retrieval: notebooks/03_scale_retrieval.ipynb
      - 04 Trait extraction: notebooks/04_trait_extraction.ipynb
      - 05 Orchard row: notebooks/05_orchard_row.ipynb
  - Results:
      - results/README.md
      - 2026-12-25 the crown look-up's field weights: results/2026-12-25-crown-field-weights.md
      - 2026-12-24 a second fresh seed, a fresh machine: results/2026-12-24-eighth-session.md
      - 2026-12-24 lost leaders re-anchored, uncut counts, K = 32: results/2026-12-24-seventh-session.md
      - 2026-12-24 the crown prior rebuilt: results/2026-12-24-sixth-session.md
      - 2026-12-24 whose branch, the trunk on the camera's points: results/2026-12-24-fifth-session.md
      - 2026-12-24 neighbour branches flagged, hidden primaries: results/2026-12-24-fourth-session.md
      - 2026-12-24 segmenter stage 2: results/2026-12-24-segmenter-stage2.md
      - 2026-12-24 fresh seeds: results/2026-12-24-fresh-seeds.md
      - 2026-12-24 raw frames: results/2026-12-24-masking.md
      - 2026-12-24 crown: results/2026-12-24-crown.md
      - 2026-12-24 traits: results/2026-12-24-traits.md
      - 2026-12-18: results/2026-12-18.md
      - 2026-12-17: results/2026-12-17.md
  - Model cards:
      - MM-Recon: model-cards/mm-recon.md
      - Crown prior: model-cards/crown.md
      - Mask segmenter: model-cards/segmenter.md
      - Mask ownership: model-cards/ownership.md
