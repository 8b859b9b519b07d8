# Deep exploration, decided: bsuite's DeepSea (environments/deep_sea.py) at growing depth N, the canonical test of the
# deep exploration that motivates Multi-TD3. Random actions find DeepSea's one reward with probability 2^-N per episode,
# so dithering needs ~2^N episodes; deep exploration needs polynomially many. Not part of `all`; needs the deepsea extra
# (pip install -e ".[deepsea]").
name: deep_sea
report: scaling                # the report kind: harness/report/scaling.py (time to solve, against a scale of envs)
title: "Deep exploration on DeepSea at growing depth"
envs: ${oc.select:budget.reproduce.deep_sea_envs,${.default_envs}}
default_envs: [deep_sea_4, deep_sea_6]   # at a budget that names no deep_sea_envs
seeds: ${oc.select:budget.reproduce.deep_sea_seeds,${budget.reproduce.trials}}
# Every variant keeps the paper's settings (the algo yamls) except its width: (64, 64) hidden units for every actor and
# critic of every variant, as bsuite's own baseline agents use small MLPs. The paper's (256, 256) and (512, 256) cost
# 4-5x more per update (42 ms against 8.5 ms a Multi-TD3 step at N = 10, measured through `harness train`), which
# would have put 10 seeds of five variants at four depths far past the budget. The steps are counted in episodes (the
# env yamls: the budget's deep_sea block); the replay buffer never fills, so its size changes nothing.
run_keys:
  - "algo.hidden=[64,64]"
scale:                         # the axis the envs lie on, for the scaling figure and the half-solve depth
  name: depth N
  values: {deep_sea_4: 4, deep_sea_6: 6, deep_sea_8: 8, deep_sea_10: 10, deep_sea_12: 12}
  episode_steps: ${.values}    # DeepSea's episodes are N steps long (budgets count them in episodes: the env yamls)
  random_success_base: 0.5     # uniformly random actions succeed in an episode with probability 0.5^N (every one of N
                               # steps must pick "right"): the dithering curve and the chances printed per depth
  env_about: >-
    bsuite's DeepSea: an N x N grid, N steps an episode, one reward (+1, minus 0.01 in move costs) for N "right"s in a
    row; which action means right is drawn per cell (bsuite's mapping seed 42, the same for every seed)
outside_score:                 # an outside definition of "solved", in its own column: bsuite's own analysis code
  label: bsuite score
  function: harness.report.bsuite_score:beats_dithering
  about: >-
    the fraction of runs that bsuite's own `deep_sea.analysis.score` counts as solved (bsuite 0.3.6, fed each run's
    per-episode record): solved at the first episode with total_bad_episodes / episode < 0.9, counted from episode 1
    (warm-up included), and only if before episode 2^N + 100, i.e. faster than dithering. Ours ("solved") asks only for
    the solve within the budget; bsuite's asks it to beat dithering, so it can be lower; see harness/report/bsuite_score.py
variants:                      # key: overrides of that variant's trials (then the run keys above)
  Multi-TD3 (N=10, beta=1e-6): [algo=multi_td3, algo.n_heads=10, algo.beta=1.0e-6]
  TD3: [algo=td3]
  Multi-TD3 (N=10, beta=0): [algo=multi_td3, algo.n_heads=10, algo.beta=0.0]
  DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  DDPG: [algo=ddpg]
run_first: ["Multi-TD3 (N=10, beta=1e-6)", TD3, "Multi-TD3 (N=10, beta=0)"]   # a run cut short still answers 7a and 7b
notes:
  - {algo: dbddpg, text: "DBDDPG: ${algo_note:RECONSTRUCTION_NOTE}"}
# The claims: (7a) and (7b) at each depth by two tests each, time to solve (a one-sided exact permutation log-rank test
# on the censored episodes to solve) and the solve fraction (one-sided Fisher); (7c) across the depths, by the depth at
# which each variant's solve fraction falls below one half, tested by the log-rank statistic stratified by depth
# (labels permuted within each depth). Holm over every p-value of the report.
claims:
  - {id: 7a, text: Multi-TD3 solves DeepSea in more seeds and sooner than TD3, test: time_to_solve,
     metrics: [episodes_to_solve, solved], a: "Multi-TD3 (N=10, beta=1e-6)", b: TD3, direction: greater}
  - {id: 7b, text: "the penalty adds: beta = 1e-6 solves in more seeds and sooner than beta = 0", test: time_to_solve,
     metrics: [episodes_to_solve, solved], a: "Multi-TD3 (N=10, beta=1e-6)", b: "Multi-TD3 (N=10, beta=0)", direction: greater}
  - {id: 7c, text: Multi-TD3 keeps solving to a greater depth than TD3, test: scaling, metrics: [episodes_to_solve],
     a: "Multi-TD3 (N=10, beta=1e-6)", b: TD3, direction: greater}
