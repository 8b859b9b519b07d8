# DDPG, paper Sec. 4.1 hyperparameter set A (docs/method.md#hyperparameters); critic joins the action at the second layer (docs/method.md#ddpg).
name: ddpg
hidden: [512, 256]
gamma: 0.95
tau: 0.01
actor_lr: 1.0e-4
critic_lr: 3.0e-4
expl_noise: 0.2
l2: 1.0e-4
batch_size: 128
buffer_size: 1000000
