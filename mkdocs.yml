# The docs site: `pip install -e ".[docs]"`, then `mkdocs build --strict` (warnings are errors)
# or `mkdocs serve`. The API pages are generated from the docstrings (mkdocstrings).
site_name: dadagger
site_description: "Query-efficient interactive imitation learning: DADAgger, DAgger and query rules in one loop."
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/results.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Concepts: concepts.md
  - Extending:
      - Writing a rule: writing-a-rule.md
      - Writing an expert: writing-an-expert.md
      - Writing an environment: writing-an-env.md
      - Bringing your own network: writing-a-network.md
  - A person as the expert: person.md
  - The benchmark:
      - The experiments and how to read them: benchmark.md
      - Label efficiency: label-efficiency.md
      - Reproducibility and durability: reproducibility.md
  - What a fit costs: compute.md
  - API reference:
      - api/index.md
      - Config: api/config.md
      - The algorithm: api/algorithm.md
      - Rules: api/rules.md
      - Selection and scoring: api/selection.md
      - Learner: api/learner.md
      - Storage: api/data.md
      - Interfaces: api/interfaces.md
      - Experts: api/experts.md
      - Environments: api/envs.md
      - Experiments: api/experiments.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_submodules: false
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
