# Local parallel sweep with joblib (pip install -e ".[sweeps]"):
#   python recipes/sac/sac.py -m hydra/launcher=local task=lap_joint reward=dense,distance,sparse seed=0,1,2
# Each run uses one core (optim.num_threads=1, collector.backend=single); n_jobs runs at once.
defaults:
  - joblib

n_jobs: 2                # runs at once: about the number of free cores
backend: loky            # separate processes (PyBullet and torch threads stay per run)
prefer: processes
