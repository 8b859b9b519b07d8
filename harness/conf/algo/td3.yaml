# TD3, paper Sec. 4.1 hyperparameter set B (docs/method.md#hyperparameters).
name: td3
hidden: [256, 256]
gamma: 0.99
tau: 0.005
actor_lr: 1.0e-4
critic_lr: 8.0e-4
expl_noise: 0.1
l2: 1.0e-4
batch_size: 256
buffer_size: 1000000
policy_delay: 2
target_noise: 0.2
target_noise_clip: 0.5
