# @package _global_
# bsuite's DeepSea at depth N = 5 (environments/deep_sea.py; pip install -e ".[deepsea]"): an N x N grid, N steps an
# episode, +1 only for N "right"s in a row (random actions: probability 2^-N an episode). Shared by every depth:
#   success: is_success  an episode succeeds when it found the treasure (the wrapper's info["is_success"])
#   solved               bsuite's "solved": more than 10% of the training episodes so far found it (avg_bad_episodes
#                        < 0.9); a solved run stops once its greedy policy found it at 3 evaluations in a row
#   steps                counted in episodes, from the budget's deep_sea block (else 200 episodes, 20 of warm-up,
#                        an evaluation every 10): total_steps = episodes x N, so every depth gets the same episodes
env:
  name: deep_sea_5
  id: environments.deep_sea:DeepSea-5-v0
  success: is_success
  solved: {fraction: 0.1, stop_after_greedy_successes: 3}
total_steps: ${mul:5,${oc.select:budget.deep_sea.episodes,200}}
start_steps: ${mul:5,${oc.select:budget.deep_sea.warmup_episodes,20}}
eval_every: ${mul:5,${oc.select:budget.deep_sea.eval_every_episodes,10}}
eval_episodes: 1             # the env and the greedy policy are deterministic: every evaluation episode is the same
checkpoint_every: ${mul:5,${oc.select:budget.deep_sea.checkpoint_every_episodes,100}}
log_every: ${mul:5,${oc.select:budget.deep_sea.eval_every_episodes,10}}
