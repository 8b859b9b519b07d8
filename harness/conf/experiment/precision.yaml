# bf16 check: do returns under precision=bf16 stay within the fp32 trial-to-trial spread? (not part of `all`)
name: precision
title: "bf16 autocast against fp32: returns"
report: precision              # harness/report/precision.py
figure_title: "fp32 and bf16 autocast: evaluation return (mean, 95% CI)"
alt: fp32 vs bf16
variants:
  TD3 fp32: [algo=td3, precision=fp32]
  TD3 bf16: [algo=td3, precision=bf16]
  Multi-TD3 (N=5) fp32: [algo=multi_td3, algo.n_heads=5, precision=fp32]
  Multi-TD3 (N=5) bf16: [algo=multi_td3, algo.n_heads=5, precision=bf16]
pairs:                         # [bf16 variant, its fp32 twin], by key
  - [TD3 bf16, TD3 fp32]
  - [Multi-TD3 (N=5) bf16, Multi-TD3 (N=5) fp32]
envs: ["${budget.reproduce.precision_env}"]
seeds: ${budget.reproduce.precision_seeds}
