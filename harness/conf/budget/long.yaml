# Long: Fig. 2's HalfCheetah at 100,000 steps (10% of the paper's 1M), with the `paper` budget's 10,000 random warm-up steps, an
# evaluation every 5,000 steps over 5 seeded episodes, fp32, 5 seeds per variant. It answers the question the 25k
# evidence leaves open: does Multi-TD3 (N = 10), behind TD3 at 25k steps, catch up, and when do the curves separate?
# Sittings of whole trials (each command is resumable; a sitting cut short loses only the trials in flight), in this
# order, each one pair of a claim:
#   reproduce fig2 --budget long --out reports/long --jobs 2 --only 'fig2/halfcheetah/td3/*' --only 'fig2/halfcheetah/multi_td3_n_10/*'
#   reproduce fig3 --budget long --out reports/long --jobs 2 --only 'fig3_n/*'      # N = 2 (N = 10 is fig2's, copied)
#   reproduce fig2 --budget long --out reports/long --jobs 2 --only 'fig2/halfcheetah/ddpg/*'
# Cost: `--dry-run` of the first sitting (2026-12-17, load 0.9 on 2 cores) gave 16.4 min a TD3 trial and 83.2 min a
# Multi-TD3 (N = 10) trial, ~249 min for its 10 trials on 2 jobs. Measured: TD3 took 24-27 min a trial two at a time
# beside review work and 46 min beside the test suite (reports/long/runs/*/td3/*/meta.json). Multi-TD3 (N = 10) took 60-68
# min a trial two at a time on an otherwise quiet machine (seeds 0 and 1, meta.json's wall_time_s), about 1.1 core-h, and
# 117 min (seed 2) with three trials and the CI run on the two cores: its 5 seeds ~6 core-h, more than one 3-hour sitting.
# N = 2 ~3 core-h (estimate). DDPG measured: 30 min a trial two at a time on quiet cores (seeds 0, 1), 50-63 min beside the
# CI run; its 5 seeds took 99.8 min on 2 cores. `--dry-run` counts what is left, from each run's checkpoint.
name: long
total_steps: 100000        # 10% of the paper's 1M
start_steps: 10000         # the `paper` budget's warm-up (Fujimoto et al.'s TD3 value; the paper states none)
eval_every: 5000           # the `paper` budget's cadence: 21 points per curve (steps 0, 5k, ..., 100k)
eval_episodes: 5           # 5 seeded greedy episodes per point (the `paper` budget: 10)
checkpoint_every: 5000
log_every: 1000
reproduce:
  separation: true           # the reports add "when do the curves separate?" per claimed pair (harness/report/separation.py)
  trials: 5                  # seeds per variant: the fewest at which an exact rank test can reach p < 0.05
  fig2_envs: [halfcheetah]
  fig2_variants_on:          # the claims' pairs only: TD3 v Multi-TD3 (1), DDPG for claim (2), DBDDPG for (3a) and (3b); no SB3
    halfcheetah: [TD3, Multi-TD3 (N=10), DDPG, DBDDPG (K=5)]
  fig3_env: halfcheetah      # so that fig3_n's N = 10 is fig2's run, copied, never trained twice
  fig3_n_variants:           # claim (4) at its ends
    Multi-TD3 (N=2): [algo=multi_td3, algo.n_heads=2]
    Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
  fig3_beta_grid: [0.0, 1.0e-6]   # not run at this budget (the commands above name fig3_n only); present so fig3 expands
  table1_env: halfcheetah
  table1_iterations: 10000
  table1_actions: 10000
  table1_rounds: 3
  precision_env: pendulum
  precision_seeds: 3
  explore_env: mountaincar
  explore_seeds: 10
sweep:
  env: halfcheetah
  seeds: 3
  trials: {beta: 8, n: 5}
  default_trials: 8        # a sweep with no count above: a grid runs all its points, any other this many
