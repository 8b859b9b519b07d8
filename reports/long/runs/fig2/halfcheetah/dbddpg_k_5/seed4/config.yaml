seed: 4
run_dir: reports/long/runs/fig2/halfcheetah/dbddpg_k_5/seed4
total_steps: 100000
start_steps: 10000
eval_every: 5000
eval_episodes: 5
checkpoint_every: 5000
log_every: 1000
device: cpu
precision: fp32
threads: 1
progress: false
logger: none
algo:
  name: dbddpg
  hidden:
  - 512
  - 256
  gamma: 0.95
  tau: 0.01
  actor_lr: 0.0001
  critic_lr: 0.0003
  expl_noise: 0.2
  l2: 0.0001
  batch_size: 128
  buffer_size: 1000000
  n_heads: 5
  mask_prob: 0.5
  shared_layers: 1
  confidence_rule: relative
  confidence_temperature: 1.0
  confidence_ema: 0.01
budget:
  name: long
  total_steps: 100000
  start_steps: 10000
  eval_every: 5000
  eval_episodes: 5
  checkpoint_every: 5000
  log_every: 1000
  reproduce:
    separation: true
    trials: 5
    fig2_envs:
    - halfcheetah
    fig2_variants_on:
      halfcheetah:
      - TD3
      - Multi-TD3 (N=10)
      - DDPG
      - DBDDPG (K=5)
    fig3_env: halfcheetah
    fig3_n_variants:
      Multi-TD3 (N=2):
      - algo=multi_td3
      - algo.n_heads=2
      Multi-TD3 (N=10):
      - algo=multi_td3
      - algo.n_heads=10
    fig3_beta_grid:
    - 0.0
    - 1.0e-06
    table1_env: halfcheetah
    table1_iterations: 10000
    table1_actions: 10000
    table1_rounds: 3
    precision_env: pendulum
    precision_seeds: 3
    explore_env: mountaincar
    explore_seeds: 10
  sweep:
    env: halfcheetah
    seeds: 3
    trials:
      beta: 8
      n: 5
env:
  name: halfcheetah
  id: HalfCheetahBulletEnv-v0
