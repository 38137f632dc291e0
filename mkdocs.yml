# The docs site: `pip install -e ".[docs]"`, then `mkdocs build --strict` (into site/) or `mkdocs serve`.
site_name: tvr_rl
site_description: Dense rewards for contact-rich manipulation from one or two demonstrations, on TorchRL
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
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
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # The docstrings document several parameters on one line ("h_0, h_g: ...") and leave types to the
            # signatures' hints: both are the house style, not mistakes.
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
              returns_multiple_items: false  # a Returns section is prose here, not one item per line
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: false
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            separate_signature: true
            filters: ["!^_"]

# Run metrics and checkpoints under docs/results are data, not pages; docs/notes/ is the unmaintained record of how
# the results were reached (built, linked from the results pages, not in the nav).
exclude_docs: |
  results/*/runs/
  results/models/
not_in_nav: |
  notes/

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Use the learned reward in your env: tutorials/learned-reward.md
      - Read the learning curves: tutorials/learning-curves.md
  - Tasks:
      - Lap joint (PyBullet): tasks/lap_joint.md
      - Door (robosuite): tasks/door.md
      - Bring your own env: bring-your-own-env.md
  - Stages:
      - TVFS: tvfs.md
      - Representation: representation.md
      - Rewards: rewards.md
      - Evaluate: evaluate.md
      - Recipes: recipes.md
      - Scale-out (Ray): scale-out.md
  - Results:
      - Reward quality: results/reward_quality.md
      - SAC on the lap joint: results/lap_joint_sac.md
      - SAC on the door: results/door_sac.md
      - The quickstart's report: results/quickstart/report/index.md
  - Beyond the paper: beyond-the-paper.md
  - Reference:
      - Config: reference/config.md
      - Config groups: reference/config-groups.md
      - Reward options: reference/reward-options.md
      - FAQ and troubleshooting: faq.md
      - Architecture: architecture.md
  - API reference:
      - api/index.md
      - tvr_rl.envs: api/envs.md
      - tvr_rl.demos: api/demos.md
      - tvr_rl.sampling: api/sampling.md
      - tvr_rl.models: api/models.md
      - tvr_rl.objectives: api/objectives.md
      - tvr_rl.training: api/training.md
      - tvr_rl.rewards: api/rewards.md
      - tvr_rl.evaluation: api/evaluation.md
      - tvr_rl.diagnostics: api/diagnostics.md
      - tvr_rl.rl: api/rl.md
      - tvr_rl.analysis: api/analysis.md
      - tvr_rl (logging, io, extras, cli): api/package.md

validation:
  links:
    anchors: warn          # a link to a heading that does not exist fails the strict build
