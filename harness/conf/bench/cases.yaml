# Our cases of `python -m harness bench` (harness.bench.cases), and what its report (harness/report/bench.py) makes of
# them: neither file's code names an algorithm. A label is the `case` of bench.json and of the report's rows. bench.json
# keeps a copy of this file (its `spec`), so that a report is drawn from what the bench measured.
cases:                       # one case each, in this order: label -> overrides
  TD3: [algo=td3]
  DDPG: [algo=ddpg]
series:                      # one case per value of --n each, labelled "<label> <letter>=<n>", in this order
  Multi-TD3:
    overrides: [algo=multi_td3]
    key: algo.n_heads                 # the key --n sets
    letter: N
    acting: Eq. 4 over all heads      # what one greedy action computes (the report's header)
    expect: Multi-TD3 should grow linearly in N (training and inference)    # the scaling section's expectation
    color: C0
  DBDDPG:
    overrides: [algo=dbddpg]
    key: algo.n_heads
    letter: K
    acting: the K x K selection
    expect: DBDDPG's inference scores K x K (proposal, critic head) pairs, so its multiply-adds grow quadratically in K
    color: C1
bf16: [TD3, Multi-TD3 N=10, DBDDPG K=5]   # timed again under precision=bf16 (with --precision bf16), as "<label> bf16"
baseline: SB3 TD3            # the report's "x <baseline>" column: each case's training time over this case's
lines: {TD3: "--", SB3 TD3: ":"}   # cases drawn across the scaling figure, with their line style
goals:                       # case's time over `over`'s (an absolute bound in ms where over is null); met where <= bound
  - {what: TD3 training iteration / SB3 TD3, case: TD3, over: SB3 TD3, bound: 0.75, time: training_ms}
  - {what: Multi-TD3 N=10 training iteration / SB3 TD3 (fp32), case: Multi-TD3 N=10, over: SB3 TD3, bound: 3.5, time: training_ms}
  - {what: Multi-TD3 N=10 training iteration / SB3 TD3 (bf16), case: Multi-TD3 N=10 bf16, over: SB3 TD3, bound: 2.5, time: training_ms}
  - {what: Multi-TD3 N=10 inference / our TD3 inference, case: Multi-TD3 N=10, over: TD3, bound: 5.0, time: inference_ms}
  - {what: Multi-TD3 N=10 inference (ms per action), case: Multi-TD3 N=10, over: null, bound: 0.25, time: inference_ms}
sb3_note: SB3's DDPG critic takes the action at the input, ours at the second layer   # after the widths of sb3.yaml
