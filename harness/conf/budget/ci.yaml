# Minutes on 2 cores: exercises every code path. Not evidence of anything.
name: ci
total_steps: 3000
start_steps: 1000
eval_every: 1000
eval_episodes: 2
checkpoint_every: 2000
log_every: 250
