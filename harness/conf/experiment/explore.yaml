# Deep exploration (issue 13): does Multi-TD3's Thompson sampling over bootstrapped heads find the sparse goal of
# MountainCarContinuous-v0 where TD3's Gaussian noise does not, and does the potential penalty add to it?
# Not part of `all`. Every variant keeps the paper's settings (the algo YAMLs).
name: explore
report: explore                # the report kind: harness/report/explore.py
scope: >-
  One task only. The second one we would add is DeepMind Control's cartpole swingup_sparse (reward only with the pole
  upright and the cart centred; the sparse task of the exploration literature, bsuite's cartpole swingup among them,
  continuous actions like the paper's), through dm-control and shimmy. It did not fit: at the evidence budget
  MountainCar alone took 1 h 55 min on 2 cores (3.9 core-hours summed over its 50 trials), most of a sitting's
  compute, and a second task at 10 seeds would double that.
title: "Deep exploration on MountainCarContinuous"
envs: ["${oc.select:budget.reproduce.explore_env,mountaincar}"]
seeds: ${oc.select:budget.reproduce.explore_seeds,${budget.reproduce.trials}}
# The run keys of every explore trial, after each variant's own overrides: the budget's `reproduce.explore_run` mapping
# where it sets a key (this experiment's own: MountainCar's 999-step episodes want other steps than fig2 at the same
# budget), else the budget's own value. Command-line overrides still come last.
run_keys:
  - "total_steps=${oc.select:budget.reproduce.explore_run.total_steps,${budget.total_steps}}"
  - "start_steps=${oc.select:budget.reproduce.explore_run.start_steps,${budget.start_steps}}"
  - "eval_every=${oc.select:budget.reproduce.explore_run.eval_every,${budget.eval_every}}"
  - "eval_episodes=${oc.select:budget.reproduce.explore_run.eval_episodes,${budget.eval_episodes}}"
  - "checkpoint_every=${oc.select:budget.reproduce.explore_run.checkpoint_every,${budget.checkpoint_every}}"
  - "log_every=${oc.select:budget.reproduce.explore_run.log_every,${budget.log_every}}"
# Multi-TD3 runs with N = 5 heads, not the N = 10 of Fig. 2: N = 5 is the setting of the paper's own beta ablation
# (Fig. 3 right, where beta = 1e-6 and beta = 0 are compared), which is what the penalty claim here asks again; and
# an N = 10 head costs twice the updates, which would have put 10 seeds of five variants past ~5 core-hours.
variants:                      # key: overrides of that variant's trials (then the run keys above)
  TD3: [algo=td3]
  DDPG: [algo=ddpg]
  Multi-TD3 (N=5, beta=1e-6): [algo=multi_td3, algo.n_heads=5, algo.beta=1.0e-6]
  Multi-TD3 (N=5, beta=0): [algo=multi_td3, algo.n_heads=5, algo.beta=0.0]
  DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
run_first: ["Multi-TD3 (N=5, beta=1e-6)", TD3, "Multi-TD3 (N=5, beta=0)"]   # a run cut short still answers both claims
# What the report says of each env it may run on, so that rendering imports no gymnasium: the episodes' time limit,
# the return gymnasium calls solved (the outside reference's threshold) and the goal position (dashed on the heatmaps).
# Gymnasium's own values; tests/test_explore.py checks them against its registry and the env, and that every budget's
# explore env is listed.
env_facts:
  MountainCarContinuous-v0: {max_episode_steps: 999, reward_threshold: 90.0, goal_position: 0.45}
env_about:                     # the report's words for the env's reward, beside its time limit
  MountainCarContinuous-v0: "+100 on reaching the flag, minus 0.1 x action^2 each step"
# The outside reference: RL Zoo's (rl-baselines3-zoo, benchmark.md) published returns on MountainCarContinuous-v0, one
# run each, after 300k steps with hyperparameters tuned for this task (Ornstein-Uhlenbeck action noise, sigma 0.5).
outside_reference:
  env_id: MountainCarContinuous-v0
  steps: 300000
  noise: Ornstein-Uhlenbeck action noise, sigma 0.5
  returns: {TD3: 93.483, DDPG: 93.512}
notes:
  - {algo: dbddpg, text: "DBDDPG: ${algo_note:RECONSTRUCTION_NOTE}"}
claims:                        # "a reaches the goal in more seeds than b", by one-sided Fisher tests of the seed counts:
                               # metrics solved (the final policy reaches the goal) and reached (in training); Holm over all
  - {id: "1", text: Multi-TD3 reaches the goal in more seeds than TD3, test: fisher, metrics: [solved, reached],
     a: "Multi-TD3 (N=5, beta=1e-6)", b: TD3, direction: greater}
  - {id: "2", text: the penalty adds to Thompson sampling, test: fisher, metrics: [solved, reached],
     a: "Multi-TD3 (N=5, beta=1e-6)", b: "Multi-TD3 (N=5, beta=0)", direction: greater}
