# Multi-TD3 (the paper's method): TD3's set B, unchanged, plus the bootstrap settings (docs/method.md#multi-td3).
defaults:
  - td3
  - _self_
name: multi_td3
n_heads: 10              # N
mask_prob: 0.3           # p
beta: 1.0e-6             # potential penalty weight, Eq. (6)
penalty_delta: 1.0e-6    # lower bound of the squared distance in the penalty
shared_layers: 1         # the first hidden layer is shared by all heads
shared_grad_scale: 1.0   # 1 = Eq. (6) as written; 1/N = Bootstrapped DQN's normalisation
