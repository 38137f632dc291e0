# VIP (Ma et al. 2023), the baseline: its embedding trained on the same two seated demos (tvr-rl train --objective vip),
# in VIP's own reward form -d(h(s'), h_g) + d(h(s), h_g): Eq. (1)'s difference (mode delta) times d(h_0, h_g) of this
# model (68.13). No discount: VIP trains no decoder (no reconstruction novelty).
name: vip
kind: dense
model: docs/results/models/lap_joint_seated_vip
mode: delta
scale: 68.13
