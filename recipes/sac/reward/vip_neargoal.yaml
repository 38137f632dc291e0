# VIP with our near-goal demo discount (v = 2, as the documented reward), in VIP's own reward form (see vip.yaml).
name: vip_neargoal
kind: dense
model: docs/results/models/lap_joint_seated_vip
mode: delta
scale: 68.13
demo_weight: 2.0
