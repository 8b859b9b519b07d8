# @package _global_
# Pendulum-v1: a fast sanity env. Per-env training settings (as RL Zoo keeps per env): a short
# warm-up and larger learning rates, so that TD3-style agents solve it within 15,000 steps.
env:
  name: pendulum
  id: Pendulum-v1
start_steps: 1000
algo:
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
