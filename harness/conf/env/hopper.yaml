# @package _global_
# PyBullet Hopper (paper Fig. 2)
env:
  name: hopper
  id: HopperBulletEnv-v0
