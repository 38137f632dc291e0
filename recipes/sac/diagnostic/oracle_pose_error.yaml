# A diagnostic, NOT a method (lap joint, reward kind=dense): - weight * (||x - x_g|| + 0.05 ||theta||) added to the reward.
name: oracle_pose_error
weight: 10.0
