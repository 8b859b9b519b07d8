# Fig. 2: return over training of the four algorithms on the PyBullet locomotion envs (paper Sec. 4.2).
name: fig2
title: "Fig. 2: return over training (DDPG, TD3, DBDDPG, Multi-TD3)"
report: returns                # the report kind: harness/report/returns.py
output: fig2                   # fig2.md, figures/fig2*.png, fig2_scores.csv
in_all: true                   # `reproduce all` runs it
variants:                      # key: overrides of that variant's trials (the key names it in every table)
  DDPG: [algo=ddpg]
  TD3: [algo=td3]
  DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
envs: ${budget.reproduce.fig2_envs}
outside: ${oc.select:budget.reproduce.fig2_outside,null}   # key -> overrides: outside references (SB3's TD3), added to the variants
variants_on: ${oc.select:budget.reproduce.fig2_variants_on,null}   # env -> the variants run there (default: all, on every env)
run_first: [TD3, Multi-TD3 (N=10), SB3 TD3, DDPG]   # on each env (one env after another), these variants' trials start
                                                    # first, in this order: a command cut short still answers Multi-TD3
                                                    # vs TD3, then the outside check, then DDPG
copies_from: [fig3_n, fig3_beta]   # a trial whose config equals a finished run of these is copied, not trained again
normalisation: rl_zoo_pybullet     # harness/conf/reference/rl_zoo_pybullet.yaml: per env, the 0 and 1 of the normalised score

figure_title: "Fig. 2: evaluation return (mean, 95% bootstrap CI; dashed: best trial; dotted: RL Zoo at 1M steps)"
intro: >-
  Solid lines: mean over trials with a 95% bootstrap CI band (the honest view). Dashed lines: the best trial, which is
  what the paper plots ("the best trials are compared in Fig. 2"). Dotted: RL Zoo's published TD3 and DDPG returns after
  1M steps (one run each, gym's `pybullet_envs` v0 tasks), for scale.
notes:                         # the header's lines, in order, each where a trial of its algorithm is in the report
  - {algo: dbddpg, text: "DBDDPG: ${algo_note:RECONSTRUCTION_NOTE}"}
  - {algo: dbddpg, key: confidence_rule, missing: "absolute (the earlier rule, softmax(-e / T))",
     text: "DBDDPG runs here use confidence_rule={value} ({runs} runs)"}
  - {run_keys: true}           # steps, warm-up, evaluations and precision of the trials
  - algo: sb3_td3
    text: >-
      SB3 TD3: Stable-Baselines3's TD3 with our set B where SB3 allows (harness/conf/algo/sb3_td3.yaml), at the same
      steps, seeds and evaluation protocol: an outside reference for our TD3 (a lockstep test shows the two updates agree
      to float32 rounding from the same weights and batches, so a difference in the curves lies in the loop, not the update)

# The claims: metric `score` (a run's mean of its last evaluations, normalised per env), test `rank` (exact rank test,
# Holm over the report's rank tests) unless said otherwise; a claim says a beats b (direction: greater).
claims_intro: "One line per claim of the paper, on the normalised scores, over the envs both variants ran on, {exact_rule}"
precondition: TD3              # "has learned on every env", before the claims
claims:
  - {id: "1", text: Multi-TD3 beats TD3, test: rank, metric: score, a: Multi-TD3 (N=10), b: TD3, direction: greater,
     envs: shared, separation: true}
  - {id: "2", text: TD3 beats DDPG, test: rank, metric: score, a: TD3, b: DDPG, direction: greater, envs: shared,
     separation: true}
  - {id: "3a", text: Multi-TD3 beats DBDDPG, test: rank, metric: score, a: Multi-TD3 (N=10), b: DBDDPG (K=5),
     direction: greater, envs: shared, separation: true}
  - {id: "3b", text: Multi-TD3 gains more over TD3 than DBDDPG over DDPG, test: gain_difference, metric: score,
     a: Multi-TD3 (N=10), a_base: TD3, b: DBDDPG (K=5), b_base: DDPG, direction: greater, envs: shared,
     formula: (IQM(Multi-TD3) - IQM(TD3)) - (IQM(DBDDPG) - IQM(DDPG))}
see_also: "(4) return grows with N, (5) beta has an interior optimum: fig3.md; (6) the runtime order of Table 1: table1.md"
checks:                        # outside references, not claims of the paper: outside the Holm family
  - text: our TD3 against SB3's TD3
    test: rank
    metric: score
    a: TD3
    b: SB3 TD3
    labels: [ours, SB3]
    meaning: {supported: our TD3 scores higher, contradicted: SB3's TD3 scores higher, undecided: no difference detected at this budget}
