# Seconds: tests only. Not evidence of anything.
name: smoke
total_steps: 300
start_steps: 100
eval_every: 100
eval_episodes: 1
checkpoint_every: 200
log_every: 50
reproduce:                 # what `python -m harness reproduce` runs at this budget
  trials: 1                  # seeds per algorithm (or grid point)
  fig2_envs: [hopper]
  fig3_env: hopper
  fig3_n_variants:
    Multi-TD3 (N=2): [algo=multi_td3, algo.n_heads=2]
    DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  fig3_beta_grid: [0.0, 1.0e-6]
  table1_env: halfcheetah
  table1_iterations: 50      # paper: 10,000
  table1_actions: 100         # paper: 10,000
  precision_env: hopper          # `reproduce precision`: bf16 against fp32 returns
  precision_seeds: 2
  explore_env: mountaincar        # `reproduce explore`: deep exploration (MountainCarContinuous-v0; not in all)
  explore_seeds: 1               # seeds per variant; the run keys are this budget's (no explore_run block)
  deep_sea_envs: [deep_sea_4]    # `reproduce deep_sea`: the easiest depth only (the pipeline, not the science)
deep_sea:                  # DeepSea's steps in episodes (harness/conf/env/deep_sea_*.yaml: steps = episodes x depth)
  episodes: 30
  warmup_episodes: 5
  eval_every_episodes: 5
  checkpoint_every_episodes: 10
sweep:                     # what `python -m sweeps` runs at this budget
  env: hopper
  seeds: 1                   # seeds per Optuna trial; the objective is their mean
  trials: {beta: 3, n: 2}    # Optuna trials per sweep
  default_trials: 2        # a sweep with no count above: a grid runs all its points, any other this many
