seed: 0
run_dir: reports/studies/n-ant-reduced/runs/n_heads_5/seed0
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
  name: multi_td3
  hidden:
  - 256
  - 256
  gamma: 0.99
  tau: 0.005
  actor_lr: 0.0001
  critic_lr: 0.0008
  expl_noise: 0.1
  l2: 0.0001
  batch_size: 256
  buffer_size: 1000000
  policy_delay: 2
  target_noise: 0.2
  target_noise_clip: 0.5
  n_heads: 5
  mask_prob: 0.3
  beta: 1.0e-06
  penalty_delta: 1.0e-06
  shared_layers: 1
  shared_grad_scale: 1.0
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
      DBDDPG (K=5):
      - algo=dbddpg
      - algo.n_heads=5
    fig3_beta_grid:
    - 0.0
    - 1.0e-06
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
  name: ant
  id: AntBulletEnv-v0
