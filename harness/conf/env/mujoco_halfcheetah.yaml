# @package _global_
# MuJoCo alternative env set
env:
  name: mujoco_halfcheetah
  id: HalfCheetah-v5
