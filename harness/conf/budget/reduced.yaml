# About an hour and a half on 2 cores for `reproduce all`, fifteen minutes per sweep. Early training only (1% of the
# paper's steps): NOT paper-scale evidence.
name: reduced
total_steps: 10000
start_steps: 2500
eval_every: 1000
eval_episodes: 2
checkpoint_every: 2500
log_every: 500
reproduce:                 # what `python -m harness reproduce` runs at this budget
  trials: 2                  # seeds per algorithm (or grid point)
  fig2_envs: [halfcheetah, ant, walker2d, hopper]   # the paper's four
  fig3_env: ant
  fig3_n_variants:
    Multi-TD3 (N=2): [algo=multi_td3, algo.n_heads=2]
    Multi-TD3 (N=5): [algo=multi_td3, algo.n_heads=5]
    Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
    Multi-TD3 (N=20): [algo=multi_td3, algo.n_heads=20]
    DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  fig3_beta_grid: [0.0, 1.0e-8, 1.0e-6, 1.0e-4, 1.0e-2]   # every other point of the paper's grid
  table1_env: halfcheetah
  table1_iterations: 2000      # paper: 10,000
  table1_actions: 10000         # paper: 10,000
  precision_env: pendulum          # `reproduce precision`: bf16 against fp32 returns
  precision_seeds: 3
sweep:                     # what `python -m sweeps` runs at this budget (Optuna; objective = Fig. 3 metric)
  env: ant
  seeds: 2                   # seeds per Optuna trial; the objective is their mean
  trials: {beta: 3, n: 3}    # Optuna trials per sweep (n: the grid's first three, N = 1, 2, 5; fig3 has N = 10)
  default_trials: 3        # a sweep with no count above: a grid runs all its points, any other this many
