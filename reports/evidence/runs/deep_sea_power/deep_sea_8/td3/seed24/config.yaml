seed: 24
run_dir: reports/evidence/runs/deep_sea_power/deep_sea_8/td3/seed24
total_steps: 8000
start_steps: 800
eval_every: 80
eval_episodes: 1
checkpoint_every: 800
log_every: 80
device: cpu
precision: fp32
threads: 1
progress: false
logger: none
algo:
  name: td3
  hidden:
  - 64
  - 64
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
budget:
  name: evidence
  total_steps: 25000
  start_steps: 2500
  eval_every: 2500
  eval_episodes: 5
  checkpoint_every: 5000
  log_every: 500
  reproduce:
    trials: 5
    fig2_envs:
    - halfcheetah
    - hopper
    fig2_outside:
      SB3 TD3:
      - algo=sb3_td3
    fig2_variants_on:
      hopper:
      - DDPG
      - TD3
      - Multi-TD3 (N=10)
      halfcheetah:
      - DDPG
      - TD3
      - DBDDPG (K=5)
      - Multi-TD3 (N=10)
      - SB3 TD3
    fig3_env: halfcheetah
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
    table1_iterations: 10000
    table1_actions: 10000
    table1_rounds: 3
    precision_env: pendulum
    precision_seeds: 3
    explore_env: mountaincar
    explore_seeds: 10
    explore_run:
      eval_episodes: 10
    deep_sea_envs:
    - deep_sea_4
    - deep_sea_6
    - deep_sea_8
    - deep_sea_10
    deep_sea_seeds: 10
    deep_sea_power_envs:
    - deep_sea_8
    - deep_sea_5
    deep_sea_power_seeds: 30
  deep_sea:
    episodes: 1000
    warmup_episodes: 100
    eval_every_episodes: 10
    checkpoint_every_episodes: 100
  sweep:
    env: halfcheetah
    seeds: 3
    trials:
      beta: 8
      n: 5
    default_trials: 8
env:
  name: deep_sea_8
  id: environments.deep_sea:DeepSea-8-v0
  success: is_success
  solved:
    fraction: 0.1
    stop_after_greedy_successes: 3
    after_warmup: true
