site_name: torch_mapirl
site_description: MAP inference for Bayesian inverse reinforcement learning (Choi & Kim, NIPS 2011) in PyTorch
docs_dir: docs
site_dir: site
strict: true
# Broken links and anchors fail the strict build, not only missing pages.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

nav:
  - Home: index.md
  - Guide: guide.md
  - Mathematics: math.md
  - Examples: examples.md
  - Studies on a cluster: cluster.md
  - Results: results.md
  - Benchmarks: benchmarks.md
  - API reference:
      - torch_mapirl: api/index.md
      - torch_mapirl.qstar (the Q* core): api/qstar.md
      - torch_mapirl.mdp: api/mdp.md
      - Likelihoods: api/likelihoods.md
      - Priors: api/priors.md
      - Rewards, posterior, fit_map: api/fitting.md
      - Inference: api/inference.md
      - Estimation: api/estimation.md
      - Demonstrations: api/data.md
      - Baselines: api/baselines.md
      - Environments: api/envs.md
      - Studies: api/studies.md
      - Metrics: api/metrics.md
      - Errors: api/errors.md
      - Reproductions: api/experiments.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  # served with the site (docs_hooks/offline_mathjax.py copies it from a pinned PyPI package)
  - javascripts/mathjax/tex-mml-chtml.js

hooks:
  - docs_hooks/offline_mathjax.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            scoped_crossrefs: true
            relative_crossrefs: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2
