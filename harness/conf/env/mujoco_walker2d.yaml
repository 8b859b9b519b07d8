# @package _global_
# MuJoCo alternative env set
env:
  name: mujoco_walker2d
  id: Walker2d-v5
