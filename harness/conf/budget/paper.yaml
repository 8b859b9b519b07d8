# The paper's scale (Sec. 4; SPEC sec. 3): for a cluster or GPU.
name: paper
total_steps: 1000000
start_steps: 10000
eval_every: 5000
eval_episodes: 10
checkpoint_every: 50000
log_every: 1000
