# SLURM through submitit (pip install -e ".[cluster]"); one job per run:
#   python recipes/sac/sac.py -m hydra/launcher=slurm preset=paper reward=dense_door,distance,sparse seed=0,1,2 \
#       logger.runs_dir=/abs/path/runs hydra.launcher.partition=<yours>
# Runs resume from their checkpoints, so a requeued (preempted) job continues where it stopped.
defaults:
  - submitit_slurm

timeout_min: 1440        # wall-clock limit of one run
cpus_per_task: 4
gpus_per_node: 0         # 1 for device=cuda
mem_gb: 16
nodes: 1
tasks_per_node: 1
partition: null          # your cluster's partition
max_num_timeout: 3       # requeues after a timeout; each continues from the last checkpoint
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
