seed: 0
run_dir: reports/runs/fig2/walker2d/dbddpg_k_5/seed0
total_steps: 10000
start_steps: 2500
eval_every: 1000
eval_episodes: 2
checkpoint_every: 2500
log_every: 500
device: cpu
precision: fp32
threads: 1
progress: false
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
  confidence_temperature: 1.0
  confidence_ema: 0.01
budget:
  name: reduced
  total_steps: 10000
  start_steps: 2500
  eval_every: 1000
  eval_episodes: 2
  checkpoint_every: 2500
  log_every: 500
  reproduce:
    trials: 2
    fig2_envs:
    - halfcheetah
    - ant
    - walker2d
    - hopper
    fig3_env: ant
    fig3_n_variants:
      Multi-TD3 (N=2):
      - algo=multi_td3
      - algo.n_heads=2
      Multi-TD3 (N=5):
      - algo=multi_td3
      - algo.n_heads=5
      Multi-TD3 (N=10):
      - algo=multi_td3
      - algo.n_heads=10
      Multi-TD3 (N=20):
      - algo=multi_td3
      - algo.n_heads=20
      DBDDPG (K=5):
      - algo=dbddpg
      - algo.n_heads=5
    fig3_beta_grid:
    - 0.0
    - 1.0e-08
    - 1.0e-06
    - 0.0001
    - 0.01
    table1_env: halfcheetah
    table1_iterations: 2000
    table1_actions: 10000
    precision_env: pendulum
    precision_seeds: 3
  sweep:
    env: ant
    seeds: 2
    trials:
      beta: 3
      n: 3
env:
  name: walker2d
  id: Walker2DBulletEnv-v0
