# A diagnostic, NOT a method (lap joint, reward kind=dense): - weight * min(||(x - x_g)_xy||, 20 mm) added to the reward.
name: oracle_lateral
weight: 10.0
