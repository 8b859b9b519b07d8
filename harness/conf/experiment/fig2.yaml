# Fig. 2: return over training of the four algorithms on the PyBullet locomotion envs (paper Sec. 4.2).
name: fig2
title: "Fig. 2: return over training"
variants:                      # label: overrides of that variant's trials
  DDPG: [algo=ddpg]
  TD3: [algo=td3]
  DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
envs: ${budget.reproduce.fig2_envs}
outside: ${oc.select:budget.reproduce.fig2_outside,null}   # label -> overrides: outside references (SB3's TD3), added to the variants
variants_on: ${oc.select:budget.reproduce.fig2_variants_on,null}   # env -> the variants run there (default: all, on every env)
run_first: [TD3, Multi-TD3 (N=10), SB3 TD3, DDPG]   # on each env (one env after another), these variants' trials start
                                                    # first, in this order: a command cut short still answers Multi-TD3
                                                    # vs TD3, then the outside check, then DDPG
