# @package _global_
# MountainCarContinuous-v0 (Gymnasium classic control; `reproduce explore`, issue 13): a sparse-reward task for deep
# exploration. +100 on reaching the flag (position >= 0.45), minus 0.1 x action^2 every step, 999 steps per episode.
# Reaching the flag is the only termination, so `success: terminated` makes an episode a success when it terminates
# before the time limit: evaluations.csv gets a success_rate column, meta.json a first_success_step. Nothing
# algorithm-specific is set here: every variant keeps the paper's settings.
env:
  name: mountaincar
  id: MountainCarContinuous-v0
  success: terminated
