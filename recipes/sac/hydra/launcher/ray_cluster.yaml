# A Ray cluster (pip install -e ".[ray]"; `ray start --head` first, or set address):
#   python recipes/sac/sac.py -m hydra/launcher=ray_cluster reward=dense,distance,sparse seed=0,1,2
defaults:
  - ray

ray:
  init:
    address: auto        # the running cluster (null: start a local one)
  remote:
    num_cpus: 2          # per run
    num_gpus: 0
