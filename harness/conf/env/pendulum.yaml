# @package _global_
# Pendulum-v1: a fast sanity env. Per-env training settings (as RL Zoo keeps per env): a short
# warm-up and larger learning rates, so that TD3-style agents solve it within 15,000 steps. The warm-up is 1,000 steps,
# or the budget's own where that is shorter (smoke's 100: a warm-up of 1,000 would outlast its 300 steps).
env:
  name: pendulum
  id: Pendulum-v1
start_steps: ${min:1000,${budget.start_steps}}
algo:
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
