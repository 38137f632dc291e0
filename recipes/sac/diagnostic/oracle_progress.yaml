# A diagnostic, NOT a method (lap joint, reward kind=dense, one view): Eq. (1) replaced by the ground-truth progress
# 1 - 10 (||x - x_g|| + 0.05 ||theta||) under the learned reward's discounts.
name: oracle_progress
