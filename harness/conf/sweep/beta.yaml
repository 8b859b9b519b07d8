# `python -m sweeps beta`: Multi-TD3's potential penalty weight beta (the paper's Fig. 3 right), with N = 5 heads.
# Log-uniform, because the paper's grid spans 1e-9..1e-2 in decades; beta = 0 (no penalty) lies outside any log range,
# so it is enqueued first as a fixed value rather than sampled.
title: Potential penalty beta (Multi-TD3, N = 5)
help: >-
  Multi-TD3 N=5, beta log-uniform over --beta-range (default 1e-9 1e-2); beta = 0 is tried first.
  TPE sampler (seeded), median pruner on the periodic evaluations (--pruner none to switch off).
base: [algo=multi_td3, algo.n_heads=5]
key: algo.beta
float: {low: 1.0e-9, high: 1.0e-2, log: true}
range_option: --beta-range
first:
  - {value: 0.0, label: no penalty}
pruner: median
axis:
  label: beta (log scale)
  scale: log
  references:
    - {value: 1.0e-6, label: "paper: 1e-6 is a good start"}
