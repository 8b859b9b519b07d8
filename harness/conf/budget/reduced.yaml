# About one to two hours on 2 cores for `reproduce all`. Early training only: NOT paper-scale evidence.
name: reduced
total_steps: 20000
start_steps: 5000
eval_every: 2500
eval_episodes: 3
checkpoint_every: 5000
log_every: 1000
reproduce:                 # what `python -m harness reproduce` runs at this budget
  trials: 2                  # seeds per algorithm (or grid point)
  fig2_envs: [halfcheetah, ant, walker2d, hopper]
  fig3_env: ant
  fig3_n_variants:
    Multi-TD3 (N=2): [algo=multi_td3, algo.n_heads=2]
    Multi-TD3 (N=5): [algo=multi_td3, algo.n_heads=5]
    Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
    Multi-TD3 (N=20): [algo=multi_td3, algo.n_heads=20]
    DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  fig3_beta_grid: [0.0, 1.0e-8, 1.0e-6, 1.0e-4, 1.0e-2]
  table1_env: halfcheetah
  table1_iterations: 2000      # paper: 10,000
  table1_actions: 10000         # paper: 10,000
