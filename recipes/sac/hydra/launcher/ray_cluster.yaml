# hydra/launcher=ray on a running Ray cluster only (pip install -e ".[ray]"; `ray start --head` first, or set
# RAY_ADDRESS): a sweep meant for the cluster fails instead of starting a Ray instance of its own here.
#   python recipes/sac/sac.py -m hydra/launcher=ray_cluster reward=dense,distance,sparse seed=0,1,2 logger.runs_dir=/shared/runs
defaults:
  - ray                  # recipes/sac/hydra/launcher/ray.yaml

ray:
  init:
    address: auto        # RAY_ADDRESS, else the cluster `ray start` started on this machine, else an error
