# @package _global_
# PyBullet Walker2D (paper Fig. 2)
env:
  name: walker2d
  id: Walker2DBulletEnv-v0
