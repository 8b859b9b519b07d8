# Fig. 3 left: Multi-TD3's degree of bootstrapping N, DBDDPG (K=5) as reference; a panel of fig3.yaml.
name: fig3_n
title: "Fig. 3 (left): degree of bootstrapping N"
report: ablation               # curves of variants that differ in one key (harness/report/ablation.py)
heading: "Left: degree of bootstrapping N"
description: >-
  The paper: increasing N increases the benefit, saturating between N = 10 and N = 20; every N beats DBDDPG (K = 5).
alt: Fig. 3 left
figure_title: "Fig. 3 (left): Multi-TD3 for several N, DBDDPG (K=5)"
axis: {key: algo.n_heads, label: N, where: {algo.name: multi_td3}}   # the key the variants differ in, and which variants have it
variants: ${budget.reproduce.fig3_n_variants}
envs: ["${budget.reproduce.fig3_env}"]
copies_from: [fig2]            # fig3's N=10 and DBDDPG are fig2's runs where the env is the same: copied, not trained again
