# Ray (pip install -e ".[ray]"): one Ray task per run, on the cluster that RAY_ADDRESS names, else the cluster
# `ray start --head` started on this machine, else a new local Ray instance (docs/scale-out.md):
#   python recipes/sac/sac.py -m hydra/launcher=ray reward=dense,distance,sparse seed=0,1,2 logger.runs_dir=/shared/runs
# Each run uses one core (optim.num_threads=1, collector.backend=single), as with hydra/launcher=local.
# Written out in full (not `defaults: [ray]`): this file shadows hydra-ray-launcher's own `ray` config.
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher

ray:
  init:                  # ray.init(...) of the sweep's driver (the machine that runs `sac.py -m`)
    address: null        # null: RAY_ADDRESS, else this machine's running cluster, else a new local instance; auto: a running cluster or fail
    object_store_memory: null  # the launcher's 75 MB default breaks joining a running cluster (ray.init refuses it there)
  remote:                # ray.remote(...) resources of one run
    num_cpus: 1          # cores per run: 1 + collector.num_workers for collector.backend=ray (its actors ask 1 each too)
    num_gpus: 0          # 1 (or 0.5: two runs per GPU) for device=cuda
