# The door reward comparison, fixed before any of its runs. Nothing here changes once a run has started: no row,
# seed or evaluation episode is added, dropped or re-chosen after results are seen; a run that crashed is rerun.
#   python benchmarks/comparison.py run benchmarks/comparison/door.yaml --block <b>   # b = 0..4, resumable
#   python benchmarks/comparison.py report benchmarks/comparison/door.yaml           # every number and figure
name: door
question: >
  On robosuite's Door (Panda), does SAC open the door sooner and more often with the learned reward (the paper's
  side-camera Eq. (1); our two-view reward with the robot not drawn, or painted out by its mask) than with
  robosuite's shaped reward, the distance reward, VIP's reward or the sparse reward?
task: door
commit: "5b179f6a202a981cbdbc69b4340f3a548064ffcc"  # the code every run checks out
preset: cpu                # 128x128 networks, batch 128; on the door: 7-D actions, episodes of 200 steps
overrides: [replay_buffer.size=30000]   # the door runs' buffer (a 1M buffer does not fit two runs in RAM here)
total_frames: 150000
eval:                      # fresh episodes: reset seeds 20000..20029, never used by an earlier choice
  every: 10000
  episodes: 30
  seed_offset: 20000
seeds: [100, 101, 102, 103, 104]   # training seeds never used before
block_size: 1              # a block: one seed for every row, on one machine (its CPU is in each run's meta.json)
experiment: comparison
runs_dir: docs/results/door_sac/runs
# The metrics, each per run, aggregated over its row's seeds (rliable: IQM with stratified-bootstrap 95% CIs):
#   auc: mean success over the evaluations from auc_from to total_frames (area under the success curve);
#   final: success at total_frames; steps to each threshold of the row's mean success curve;
#   P(row > baseline) and P(row > reference) with bootstrap CIs; performance profiles of auc and final.
auc_from: 10000
thresholds: [0.5, 0.8]
baseline: distance
reference: door_paper
rows:
  - name: door_paper
    about: "the paper's reward: Eq. (1) of the side camera (sideview), no discount"
    overrides: [reward=dense_paper, reward.model=docs/results/models/door]
  - name: dense_door
    about: "the documented method: 0.1 sideview + 0.9 handleview_masked (the robot not drawn: a simulator privilege)"
    overrides: [reward=dense_door]
  - name: dense_door_painted
    about: "the documented method with handleview_painted: the robot painted one colour by its mask, the door behind it hidden"
    overrides: [reward=dense_door, "reward.views=[{model: docs/results/models/door_painted, novelty_weight: 0.0}]"]
  - name: vip_door
    about: "VIP (Ma et al. 2023) trained on the door model's two expert demos, VIP's own reward form, no discount"
    overrides: [reward=vip_door]
  - name: vip_door_neargoal
    about: "VIP + the near-goal demo discount (weight 2)"
    overrides: [reward=vip_door, reward.demo_weight=2.0]
  - name: env
    about: "robosuite's shaped Door reward (reach, grasp, turn the handle, open)"
    overrides: [reward=env]
  - name: distance
    about: "the paper's hand-crafted baseline: -gamma ||x - x_g||, the gripper to the handle (reach only)"
    overrides: [reward=distance]
  - name: sparse
    about: "1 on success (the hinge past 0.3 rad), else 0"
    overrides: [reward=sparse]
