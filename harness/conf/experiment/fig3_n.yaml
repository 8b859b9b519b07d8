# Fig. 3 left: Multi-TD3's degree of bootstrapping N on Ant, DBDDPG (K=5) as reference.
name: fig3_n
title: "Fig. 3 (left): degree of bootstrapping N"
variants: ${budget.reproduce.fig3_n_variants}
envs: ["${budget.reproduce.fig3_env}"]
