# Fig. 3 right: Multi-TD3 with N = 5, reward (mean of the last five evaluations) against beta; a panel of fig3.yaml.
name: fig3_beta
title: "Fig. 3 (right): potential penalty beta at N = 5"
report: grid_curve             # the metric against a grid's value (harness/report/ablation.py)
heading: "Right: potential penalty beta at N = 5"
description: >-
  Each point: mean of the last 5 evaluations, averaged over trials (95% bootstrap CI). The paper: reward rises with beta
  up to an optimum, then falls; "a value of 1e-6 is a good start" (marked).
alt: Fig. 3 right
figure_title: "Fig. 3 (right): Multi-TD3, N = 5"
mark: {value: 1.0e-6, label: "paper: 1e-6 is a good start"}
grid: {key: algo.beta, label: beta, values: "${budget.reproduce.fig3_beta_grid}"}   # one variant per value: beta=<value>
base: [algo=multi_td3, algo.n_heads=5]    # every grid point's overrides, then algo.beta=<value>
variants: {}
envs: ["${budget.reproduce.fig3_env}"]
copies_from: [fig2, fig3_n]    # beta=1e-6 is fig3_n's N=5 run
