# Seconds: tests only. Not evidence of anything.
name: smoke
total_steps: 300
start_steps: 100
eval_every: 100
eval_episodes: 1
checkpoint_every: 200
log_every: 50
