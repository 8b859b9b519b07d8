# The paper's scale (Sec. 4; docs/method.md#budgets): for a cluster or GPU.
name: paper
total_steps: 1000000
start_steps: 10000
eval_every: 5000
eval_episodes: 10
checkpoint_every: 50000
log_every: 1000
reproduce:                 # what `python -m harness reproduce` runs at this budget
  trials: 4                  # seeds per algorithm (or grid point)
  fig2_envs: [halfcheetah, ant, walker2d, hopper]
  fig3_env: ant
  fig3_n_variants:
    Multi-TD3 (N=2): [algo=multi_td3, algo.n_heads=2]
    Multi-TD3 (N=5): [algo=multi_td3, algo.n_heads=5]
    Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
    Multi-TD3 (N=20): [algo=multi_td3, algo.n_heads=20]
    DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  fig3_beta_grid: [0.0, 1.0e-9, 1.0e-8, 1.0e-7, 1.0e-6, 1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]
  table1_env: halfcheetah
  table1_iterations: 10000      # paper: 10,000
  table1_actions: 10000         # paper: 10,000
  precision_env: pendulum          # `reproduce precision`: bf16 against fp32 returns
  precision_seeds: 4
sweep:                     # what `python -m sweeps` runs at this budget
  env: ant
  seeds: 4                   # seeds per Optuna trial; the objective is their mean
  trials: {beta: 30, n: 5}   # Optuna trials per sweep (n: 5 = the whole grid)
  default_trials: 30       # a sweep with no count above: a grid runs all its points, any other this many
