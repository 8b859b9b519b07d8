# Primary config: run-level keys. Numbers that scale an experiment come from the budget group;
# an env config may override any of them (and algo values), as RL Zoo does per env.
defaults:
  - _self_
  - algo: td3
  - budget: ci
  - env: halfcheetah

seed: 0
run_dir: null            # default: runs/{env}__{algo}__{seed}__{time}
total_steps: ${budget.total_steps}
start_steps: ${budget.start_steps}
eval_every: ${budget.eval_every}
eval_episodes: ${budget.eval_episodes}
checkpoint_every: ${budget.checkpoint_every}
log_every: ${budget.log_every}
device: cpu              # cpu | cuda | cuda:N | auto
precision: fp32          # fp32 | bf16 (bfloat16 autocast in updates; weights, optimisers, losses and acting stay fp32)
threads: 1               # torch intra-op threads per trial
progress: true           # progress bar on the terminal
logger: none             # none | tensorboard: also write metrics and evaluations as TensorBoard events to <run_dir>/tb/ (pip install -e ".[tensorboard]"); the CSVs stay the record
