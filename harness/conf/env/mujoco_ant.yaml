# @package _global_
# MuJoCo alternative env set
env:
  name: mujoco_ant
  id: Ant-v5
