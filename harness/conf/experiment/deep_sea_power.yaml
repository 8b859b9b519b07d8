# Deep exploration, with a design chosen for power before its runs (the `deep_sea` experiment's committed runs chose it;
# they stay valid beside it). Not part of `all`; needs the deepsea extra (pip install -e ".[deepsea]").
#
# Why this design (from reports/evidence/deep_sea.md, 10 seeds a variant at depths 4, 6, 8, 10, 1,000 episodes):
# - depth 8 is the one depth where TD3 solved 10-40% of its runs (2 of 10, at episodes 359 and 529: after the warm-up);
#   depth 6 is solved by most runs of both sides, depth 10 by none, depth 4 by random actions with probability 0.60;
# - fresh seeds (from 10): the seeds 0-9 that chose the design are not its evidence;
# - "solved" is checked only after the warm-up (env.solved.after_warmup): there, 1 of the 10 Multi-TD3 runs at depth 8
#   was "solved" at episode 7 by the luck of its random warm-up; checked after it, random actions solve depth 8 with
#   probability 9e-13 and depth 5 with 0.0008 (closed form: survival.random_agent_solve_probability, printed in the report);
# - depth 5 is the positive control: random actions cannot pass it (0.0008), and both variants solved depth 6 in most runs;
# - the primary test, named before the runs: claim (7a) at depth 8 on "solved within the budget" by the one-sided Fisher
#   exact test; the log-rank test on the episodes to solve is secondary, and Holm runs over the report's whole family.
#   Its power against 0.2 solved (TD3) v 0.5 (Multi-TD3) at 30 runs a side: 0.71 (exact, alpha 0.05, before Holm;
#   `primary.alternative` below: the report prints it from survival.fisher_power).
# - 1,000 episodes, as `deep_sea` (bsuite uses 10,000: ten times the cost); widths (64, 64) as `deep_sea`.
# - Budget, decided during the first sitting (the primary pair ran at ~1/3 of its quiet speed beside the test suites):
#   the control runs 10 seeds a side (seeds_on), enough to show "most runs"; beta = 0 (claim 7b) is left out of this
#   design, so that the primary pair fits the session; 7b stays decided on `deep_sea`'s runs.
name: deep_sea_power
report: scaling
title: "Deep exploration on DeepSea, a design chosen for power: depth 8, 30 fresh seeds a side"
envs: ${oc.select:budget.reproduce.deep_sea_power_envs,${.default_envs}}
default_envs: [deep_sea_4, deep_sea_5]   # at a budget that names no deep_sea_power_envs (smoke, ci): the pipeline only
seeds: ${oc.select:budget.reproduce.deep_sea_power_seeds,${budget.reproduce.trials}}
first_seed: 10
seeds_on: {deep_sea_5: 10}     # the control: at most 10 seeds a side (seeds 10-19)
run_keys:
  - "algo.hidden=[64,64]"
  - "+env.solved.after_warmup=true"
scale:
  name: depth N
  values: {deep_sea_4: 4, deep_sea_5: 5, deep_sea_6: 6, deep_sea_8: 8, deep_sea_10: 10}
  episode_steps: ${.values}
  random_success_base: 0.5
  env_about: >-
    bsuite's DeepSea: an N x N grid, N steps an episode, one reward (+1, minus 0.01 in move costs) for N "right"s in a
    row; which action means right is drawn per cell (bsuite's mapping seed 42, the same for every seed)
primary:                       # the test named before the runs, and the alternative its power is stated against
  claim: 7a
  env: deep_sea_8
  metric: solved
  alternative: {b: 0.2, a: 0.5}   # TD3 solving 20% (its committed depth-8 rate) against Multi-TD3 solving 50%
outside_score:                 # an outside definition of "solved", in its own column: bsuite's own analysis code
  label: bsuite score
  function: harness.report.bsuite_score:beats_dithering
  about: >-
    the fraction of runs that bsuite's own `deep_sea.analysis.score` counts as solved (bsuite 0.3.6, fed each run's
    per-episode record): solved at the first episode with total_bad_episodes / episode < 0.9, counted from episode 1
    (warm-up included), and only if before episode 2^N + 100, i.e. faster than dithering. Ours ("solved") asks only for
    the solve within the budget; bsuite's asks it to beat dithering, so it can be lower; see harness/report/bsuite_score.py
variants:
  Multi-TD3 (N=10, beta=1e-6): [algo=multi_td3, algo.n_heads=10, algo.beta=1.0e-6]
  TD3: [algo=td3]
variants_on:                   # the control needs only the primary pair
  deep_sea_4: ["Multi-TD3 (N=10, beta=1e-6)", TD3]
  deep_sea_5: ["Multi-TD3 (N=10, beta=1e-6)", TD3]
run_first: ["Multi-TD3 (N=10, beta=1e-6)", TD3]
claims:
  - {id: 7a, text: Multi-TD3 solves DeepSea in more seeds and sooner than TD3, test: time_to_solve,
     metrics: [solved, episodes_to_solve], a: "Multi-TD3 (N=10, beta=1e-6)", b: TD3, direction: greater, envs: [deep_sea_8]}
