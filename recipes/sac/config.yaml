# SAC on one task with one reward: python recipes/sac/sac.py preset=smoke reward=distance
# Every key is declared once, typed and documented, in tvr_rl/rl/config.py (SACConfig): unknown keys and values of the
# wrong type fail. Order: the schema, the reward (reward/<name>.yaml), the preset (preset/<name>.yaml), the command
# line; a diagnostic (NOT a method, privileged state) is added with +diagnostic=<name> (diagnostic/<name>.yaml).
defaults:
  - sac_schema
  - _self_
  - reward: distance  # dense (the documented method) | dense_paper (Eq. (1) alone) | dense_door | vip | vip_neargoal | vip_door | distance | sparse | env
  - preset: cpu       # smoke (seconds, for tests) | quickstart (the quickstart's runs) | cpu (lap joint on a 2-core CPU) | paper (door)

hydra:
  job:
    chdir: false  # never change directory: relative paths mean what they say
  run:
    dir: ${logger.runs_dir}/${logger.experiment}/${task}/${reward.name}/seed_${seed}/hydra
  sweep:
    dir: ${logger.runs_dir}/${logger.experiment}
    subdir: ${task}/${reward.name}/seed_${seed}/hydra
