# The paper's reward alone: Eq. (1) on the committed lap-joint model, no discount of ours.
name: dense_paper
kind: dense
model: docs/results/models/lap_joint_seated
novelty_weight: 0.0
