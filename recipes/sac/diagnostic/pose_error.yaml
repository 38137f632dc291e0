# @package _global_
# A diagnostic ceiling, NOT a method (lap joint): the reward is -10 (||x - x_g|| + 0.05 ||theta||), the ground-truth
# pose error, rotation included. The runs go to <task>/pose_error/.
diagnostic:
  name: pose_error
reward:
  name: pose_error
