# The documented learned reward of the lap joint: the paper's Eq. (1) on the committed model of seated-goal demos,
# with our reconstruction-novelty discount (weight 2, the checkpoint's default) and near-goal demo discount (weight 2).
# Change one field with the usual override, e.g. reward.demo_weight=0 or reward.model=docs/results/models/lap_joint.
name: dense
kind: dense
model: docs/results/models/lap_joint_seated
demo_weight: 2.0
