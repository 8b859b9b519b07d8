# @package _global_
# PyBullet HalfCheetah (paper Fig. 2)
env:
  name: halfcheetah
  id: HalfCheetahBulletEnv-v0
