# Published returns on the PyBullet locomotion tasks: RL Zoo's (rl-baselines3-zoo) benchmark, TD3 and DDPG after 1M
# steps, one run each, on gym's `pybullet_envs` `*BulletEnv-v0` tasks (a sibling of today's gymnasium port). An experiment
# that names this file (`normalisation: rl_zoo_pybullet`) scores each run per env as (score - low) / (high - low).
low: step0      # the only rule for low: the mean step-0 return (the untrained policies) of every run on that env
low_source: the mean step-0 return of all runs on that env (the untrained policies)
high_source: RL Zoo's published TD3 return after 1M steps on that env's PyBullet task (one run, gym's pybullet_envs v0 tasks)
high: &td3 {halfcheetah: 2822.0, ant: 3300.0, walker2d: 2214.0, hopper: 2682.0}
note: >-
  Normalised score per env: (score - mean step-0 return of all runs on that env) / (RL Zoo's TD3 at 1M steps - that),
  so 0 = untrained and 1 = RL Zoo's published TD3 after 1M steps (one run, gym's pybullet_envs v0 tasks).
axis: 0 = untrained, 1 = RL Zoo TD3 at 1M steps     # the performance profiles' axis
lines:          # drawn dotted on the return figure, for scale (label: env -> return)
  RL Zoo TD3, 1M steps (1 run): *td3
  RL Zoo DDPG, 1M steps (1 run): {halfcheetah: 2078.0, ant: 2399.0, walker2d: 1388.0, hopper: 1157.0}
