# The lap-joint reward comparison, fixed before any of its runs. Nothing here changes once a run has started: no row,
# seed or evaluation episode is added, dropped or re-chosen after results are seen; a run that crashed is rerun.
#   python benchmarks/comparison.py run benchmarks/comparison/lap_joint.yaml --block <b>   # b = 0..9, resumable
#   python benchmarks/comparison.py report benchmarks/comparison/lap_joint.yaml           # every number and figure
name: lap_joint
question: >
  On the lap joint, does SAC learn sooner and end higher with the learned reward (the paper's Eq. (1), and each of
  our additions on top of it) than with the distance reward, the pose-error reward, VIP's reward or the sparse reward?
task: lap_joint
commit: "774e1d316c97e6ab17fab681a3c9e7aa0038e808"  # the code every run checks out
preset: cpu                # 50 epochs of 1000 env steps, 128x128 networks, batch 128, 50k-transition buffer
total_frames: 50000
eval:                      # fresh episodes: reset seeds 20000..20029, never used by an earlier choice
  every: 5000
  episodes: 30
  seed_offset: 20000
seeds: [100, 101, 102, 103, 104, 105, 106, 107, 108, 109]   # training seeds never used before
block_size: 1              # a block: one seed for every row, on one machine (its CPU is in each run's meta.json)
experiment: comparison
runs_dir: docs/results/lap_joint_sac/runs
# The metrics, each per run, aggregated over its row's seeds (rliable: IQM with stratified-bootstrap 95% CIs):
#   auc: mean success over the evaluations from auc_from to total_frames (area under the success curve);
#   final: success at total_frames; steps to each threshold of the row's mean success curve;
#   P(row > baseline) and P(row > reference) with bootstrap CIs; performance profiles of auc and final.
auc_from: 5000
thresholds: [0.5, 0.8]
baseline: distance
reference: dense_paper
rows:
  - name: dense_paper
    about: "the paper's reward: Eq. (1) on the model of the paper's two demos, no discount"
    overrides: [reward=dense_paper]
  - name: paper_novelty
    about: "+ the reconstruction-novelty discount (ours, weight 2)"
    overrides: [reward=dense_paper, reward.novelty_weight=2.0]
  - name: paper_novelty_seated
    about: "+ novelty, on the model of the seated-goal demos (ours)"
    overrides: [reward=dense_paper, reward.model=docs/results/models/lap_joint_seated, reward.novelty_weight=2.0]
  - name: paper_novelty_neargoal
    about: "+ novelty + the near-goal demo discount (ours, weight 2)"
    overrides: [reward=dense_paper, reward.novelty_weight=2.0, reward.demo_weight=2.0]
  - name: dense
    about: "the documented method: seated-goal demos + novelty + near-goal discount (reward=dense)"
    overrides: [reward=dense]
  - name: vip
    about: "VIP (Ma et al. 2023) trained on the same two seated demos, VIP's own reward form, no discount"
    overrides: [reward=vip]
  - name: vip_neargoal
    about: "VIP + the near-goal demo discount (VIP has no decoder: no reconstruction novelty)"
    overrides: [reward=vip_neargoal]
  - name: distance
    about: "the paper's hand-crafted baseline: -gamma ||x - x_g|| (blind to rotation)"
    overrides: [reward=distance]
  - name: pose_error
    about: "hand-crafted, rotation included: -10 (||x - x_g|| + 0.05 ||theta||); reads simulator state"
    overrides: [reward=distance, +diagnostic=pose_error]
  - name: sparse
    about: "1 on success, else 0"
    overrides: [reward=sparse]
