# `python -m sweeps n`: Multi-TD3's degree of bootstrapping N (the paper's Fig. 3 left), over the paper's grid.
# A grid runs each point once, in this order, and is never pruned: `--trials K` runs its first K points.
title: Degree of bootstrapping N (Multi-TD3)
help: Multi-TD3, N over the grid {1, 2, 5, 10, 20}, each point once, no pruning.
base: [algo=multi_td3]
key: algo.n_heads
grid: [1, 2, 5, 10, 20]
axis:
  label: N (bootstrapped heads)
  scale: log
