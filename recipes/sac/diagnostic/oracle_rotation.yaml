# A diagnostic, NOT a method (lap joint, reward kind=dense): - weight * ||theta|| (B's rotation vector) added to the reward.
name: oracle_rotation
weight: 0.5
