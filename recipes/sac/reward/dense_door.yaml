# The documented learned reward of the door (task=door): the side camera's Eq. (1) and Eq. (1) of a view of the door
# with the robot not drawn (handleview_masked, ours), their weighted mean 0.1 / 0.9.
name: dense_door
kind: dense
model: docs/results/models/door
novelty_weight: 0.0
views:
  - model: docs/results/models/door_masked
    novelty_weight: 0.0
reduce: mean
weights: [0.1, 0.9]
