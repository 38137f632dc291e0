# The paper's reward alone: Eq. (1) on the committed model of the paper's demos (docs/results/models/lap_joint), no discount of ours.
name: dense_paper
kind: dense
model: docs/results/models/lap_joint
novelty_weight: 0.0
