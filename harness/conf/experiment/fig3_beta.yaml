# Fig. 3 right: Multi-TD3 with N = 5 on Ant, reward (mean of the last five evaluations) against beta.
name: fig3_beta
title: "Fig. 3 (right): potential penalty beta at N = 5"
beta_grid: ${budget.reproduce.fig3_beta_grid}
variants: {}                   # filled from beta_grid: one variant per beta
base: [algo=multi_td3, algo.n_heads=5]
envs: ["${budget.reproduce.fig3_env}"]
