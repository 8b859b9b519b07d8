# Minutes on 2 cores: exercises every code path. Not evidence of anything.
name: ci
total_steps: 2000
start_steps: 1000
eval_every: 500
eval_episodes: 2
checkpoint_every: 1000
log_every: 250
reproduce:                 # what `python -m harness reproduce` runs at this budget
  trials: 2                  # seeds per algorithm (or grid point)
  fig2_envs: [hopper]
  fig3_env: ant
  fig3_n_variants:
    Multi-TD3 (N=2): [algo=multi_td3, algo.n_heads=2]
    Multi-TD3 (N=5): [algo=multi_td3, algo.n_heads=5]
    DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  fig3_beta_grid: [0.0, 1.0e-6, 1.0e-3]
  table1_env: halfcheetah
  table1_iterations: 300      # paper: 10,000
  table1_actions: 1000         # paper: 10,000
  precision_env: pendulum          # `reproduce precision`: bf16 against fp32 returns
  precision_seeds: 2
  explore_env: mountaincar        # `reproduce explore`: deep exploration (MountainCarContinuous-v0; not in all)
  explore_seeds: 2               # seeds per variant; the run keys are this budget's (no explore_run block)
sweep:                     # what `python -m sweeps` runs at this budget
  env: hopper
  seeds: 2                   # seeds per Optuna trial; the objective is their mean
  trials: {beta: 4, n: 3}    # Optuna trials per sweep
  default_trials: 3        # a sweep with no count above: a grid runs all its points, any other this many
