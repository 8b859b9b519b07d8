# Table 1: per-iteration training time and per-action inference time, normalised by Multi-TD3 N=5.
name: table1
title: "Table 1: training and inference time"
report: runtime                # the report kind: harness/report/runtime.py (profiles, not trials: harness/timing.py)
output: table1
in_all: true
variants:
  Multi-TD3 (N=5): [algo=multi_td3, algo.n_heads=5]
  Multi-TD3 (N=10): [algo=multi_td3, algo.n_heads=10]
  TD3: [algo=td3]
  DBDDPG (K=5): [algo=dbddpg, algo.n_heads=5]
  DDPG: [algo=ddpg]
reference: Multi-TD3 (N=5)
paper:                          # the paper's Table 1, normalised by Multi-TD3 N=5 (DDPG not reported)
  training: {Multi-TD3 (N=5): 1.0, Multi-TD3 (N=10): 2.31, TD3: 0.609, DBDDPG (K=5): 2.817}
  inference: {Multi-TD3 (N=5): 1.0, Multi-TD3 (N=10): 1.982, TD3: 0.144, DBDDPG (K=5): 3.9603}
env: ${budget.reproduce.table1_env}
iterations: ${budget.reproduce.table1_iterations}
actions: ${budget.reproduce.table1_actions}
rounds: ${oc.select:budget.reproduce.table1_rounds,1}   # the iterations and actions split into rounds, every variant once a round
notes:
  - {algo: dbddpg, text: "DBDDPG: ${algo_note:RECONSTRUCTION_NOTE}"}
claims:                        # the paper's order of each time holds here (test runtime_order: harness/report/runtime.py)
  - {id: "6", text: training order of Table 1, test: runtime_order, metric: training_ms, order: paper.training}
  - {id: "6", text: inference order of Table 1, test: runtime_order, metric: inference_ms, order: paper.inference}
