# About one to two hours on 2 cores for `reproduce all`. Early training only: NOT paper-scale evidence.
name: reduced
total_steps: 20000
start_steps: 5000
eval_every: 2500
eval_episodes: 3
checkpoint_every: 5000
log_every: 1000
