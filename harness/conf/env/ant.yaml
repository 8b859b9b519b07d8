# @package _global_
# PyBullet Ant (paper Figs. 2 and 3)
env:
  name: ant
  id: AntBulletEnv-v0
