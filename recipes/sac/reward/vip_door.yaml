# VIP (Ma et al. 2023) on the door (task=door): its embedding trained on the door model's two expert demos
# (tvr-rl train --objective vip), in VIP's own reward form: Eq. (1)'s difference (mode delta) times d(h_0, h_g) of
# this model (65.50). No discount (the near-goal demo discount breaks it on the door: docs/results/reward_quality.md).
name: vip_door
kind: dense
model: docs/results/models/door_vip
mode: delta
scale: 65.50
