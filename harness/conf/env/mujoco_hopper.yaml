# @package _global_
# MuJoCo alternative env set
env:
  name: mujoco_hopper
  id: Hopper-v5
