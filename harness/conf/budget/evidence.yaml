# Evidence: the largest budget that 2 cores can finish in a few sittings, designed so that its reports can decide
# something. Not the paper's scale (1M steps); every report says so. Sized with `reproduce ... --dry-run` (on a quiet
# machine; under load the probe runs slow and says so), then corrected by what the first sitting measured: a trial
# takes ~1.2-1.5x the dry-run figure with two trials sharing the caches and their evaluations, more beside other work
# (TD3 on HalfCheetah: 185 s alone with its twin, up to 935 s beside the test suite; Multi-TD3 N=10: 870-1070 s;
# SB3's TD3: 320 s). Each command below is resumable and fits one sitting (<= 5 core-hours, 2.5 h on 2 cores):
#   reproduce fig2 --budget evidence --out reports/evidence --only 'fig2/halfcheetah/*'   ~3.6 core-h (5 variants)
#   reproduce fig2 --budget evidence --out reports/evidence --only 'fig2/hopper/*'        ~2 core-h (3 variants)
#   reproduce fig3 --budget evidence --out reports/evidence --only 'fig3_n/*'             ~1.7 core-h (N=10, DBDDPG: fig2's)
#   reproduce fig3 --budget evidence --out reports/evidence --only 'fig3_beta/*'          ~1.4 core-h (1e-6: fig3_n's N=5)
# fig3's N=10 and DBDDPG (K=5) are fig2's HalfCheetah runs and beta=1e-6 is its N=5 run: the same config and seed,
# copied from the finished run (its meta.json says `copied_from`), never trained twice; `--dry-run` lists them as copies.
#   reproduce table1 --budget evidence --out reports/evidence                             minutes
#   reproduce explore --budget evidence --out reports/evidence                            3.9 core-h (1 h 55 min measured)
# (The two fig3 commands also fit one sitting together: `reproduce fig3 ...`, ~3 core-h.)
# The whole fig2 + fig3 + table1 set: ~9.5 core-hours. The report of a command always covers its whole figure and lists
# the trials still missing.
name: evidence
total_steps: 25000         # 2.5% of the paper's 1M: early learning only, but well past the warm-up (30k did not fit one sitting)
start_steps: 2500          # warm-up = 10% of the steps (the paper: 10k of 1M = 1%); shorter would start updates on too little data
eval_every: 2500           # 11 points per curve (steps 0, 2.5k, ..., 25k)
eval_episodes: 5           # the mean of 5 seeded greedy episodes per point; returns vary little across episodes on these envs
checkpoint_every: 5000
log_every: 500
reproduce:
  trials: 5                  # seeds per algorithm: the fewest at which a rank test can reach p < 0.05 (3 v 3 cannot)
  fig2_envs: [halfcheetah, hopper]   # two of the paper's four: HalfCheetah (low seed-to-seed spread) and Hopper (learns
                                     # fastest early); Ant and Walker2D left out (two envs at 5 seeds beat four at 2)
  fig2_outside:               # an outside reference: Stable-Baselines3's TD3 with our set B (harness/conf/algo/sb3_td3.yaml)
    SB3 TD3: [algo=sb3_td3]    # at the same steps, seeds and evaluation protocol; needs the bench extra (pip install -e ".[bench]")
  fig2_variants_on:           # DBDDPG on HalfCheetah only: measured trials ran at ~1.2x the dry-run estimate (two trials
    hopper: [DDPG, TD3, Multi-TD3 (N=10)]   # sharing the caches, evaluations), and Hopper's 5 DBDDPG trials did not fit;
    halfcheetah: [DDPG, TD3, DBDDPG (K=5), Multi-TD3 (N=10), SB3 TD3]   # SB3's TD3 on HalfCheetah only
  fig3_env: halfcheetah      # the paper uses Ant; HalfCheetah here so that fig3's N=10 and DBDDPG are fig2's runs
  fig3_n_variants:            # N = 20 left out: 20 min a run (5 seeds: ~1.6 core-h), and it would not let fig3 fit one
                              # sitting; claim (4) is tested as N = 10 against N = 2, with N = 5 between
    Multi-TD3 (N=2): [algo=multi_td3, algo.n_heads=2]
    Multi-TD3 (N=5): [algo=multi_td3, algo.n_heads=5]
    Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
    DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  fig3_beta_grid: [0.0, 1.0e-6, 1.0e-2]   # 0, the paper's 1e-6 (= the N=5 run) and 1e-2: an interior optimum needs both
                                         # ends and a point between; 1e-4 was left out when fig3 measured ~20 min over a sitting
  table1_env: halfcheetah
  table1_iterations: 10000      # the paper's protocol
  table1_actions: 10000
  table1_rounds: 3              # 3 rounds of 3,334 iterations and actions, the variants in turn: the claim needs the
                                # same order in every round (a slow spell of a shared machine cannot fake it)
  precision_env: pendulum
  precision_seeds: 3
  explore_env: mountaincar        # `reproduce explore` (not in all; measured 1 h 55 min on 2 cores): MountainCarContinuous-v0
  explore_seeds: 10              # seeds per variant (5 variants): success is yes/no per seed, and Fisher's test needs many
  explore_run:                   # the explore trials' own run keys (harness/conf/experiment/explore.yaml); the others are the
    eval_episodes: 10            # budget's (25,000 steps = 25 episodes of 999, 2,500 warm-up): final success rate in 10% steps
  deep_sea_envs: [deep_sea_4, deep_sea_6, deep_sea_8, deep_sea_10]   # `reproduce deep_sea` (not in all): from the depth
                             # every variant should solve (random actions solve depth 4 within the budget with
                             # probability 0.60) to two where dithering has well under a 10% chance (0.035 at 8, 0.009 at 10)
  deep_sea_seeds: 10         # per variant and depth: a solve count against 0 of 10 needs 4 of 10 for Fisher's p < 0.05
  deep_sea_power_envs: [deep_sea_8, deep_sea_5]   # `reproduce deep_sea_power`: the primary depth first, then the control
  deep_sea_power_seeds: 30   # seeds 10-39 a variant: power 0.71 for 0.2 v 0.5 solved (one-sided Fisher, alpha 0.05);
                             # ~2.3 core-h by the committed depth-8 wall times (TD3 34 s, Multi-TD3 N=10 100 s a run)
deep_sea:                  # DeepSea's steps in episodes (harness/conf/env/deep_sea_*.yaml: steps = episodes x depth)
  episodes: 1000             # per run, at every depth (1,000 x N steps); a solved run stops early (env.solved)
  warmup_episodes: 100       # 10% of the episodes, this budget's warm-up ratio: uniformly random actions
  eval_every_episodes: 10    # one greedy episode each (deterministic env and policy)
  checkpoint_every_episodes: 100
sweep:                     # what `python -m sweeps` runs at this budget
  env: halfcheetah
  seeds: 3
  trials: {beta: 8, n: 5}
  default_trials: 8        # a sweep with no count above: a grid runs all its points, any other this many
