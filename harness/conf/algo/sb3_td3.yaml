# Stable-Baselines3's TD3 as an outside reference for our TD3 (harness/outside.py), set to our TD3's
# hyperparameter set B (td3.yaml, paper Sec. 4.1) wherever SB3 allows. The key names are td3.yaml's where
# the meaning is the same, so env configs that override algo keys (e.g. pendulum.yaml's learning rates)
# apply to both. Checked by harness.outside.check_config (not by algorithms.make_config).
#
# Not an algo key: SB3's `learning_starts` is the run-level `start_steps` (uniform random actions for the
# first start_steps steps, one update per step after step start_steps, exactly our schedule).
#
# Where SB3 differs from our TD3 whatever these values are:
#  - Actions: SB3 rescales actions to [-1, 1] for everything it learns: the actor's tanh output, the stored
#    (replay) actions, the critic's action input, all noises and the clipping; predict() maps them back to
#    [low, high]. Ours works in env units (tanh scaled to [low, high], noise times max_action). On a
#    symmetric box the two are the same function up to that affine map; the critics see a rescaled input.
#  - Networks: SB3's critic concatenates (s, a) at the input, as ours (Fujimoto's layout), but runs two
#    separate nn.Sequential Q-nets instead of one batched ensemble. Initialisation: torch's nn.Linear
#    default (weights kaiming_uniform(a=sqrt(5)) = U(+-1/sqrt(fan_in)), biases U(+-1/sqrt(fan_in))), the
#    same distribution as ours, but drawn from torch's global generator seeded by SB3 (not from ours).
#  - Optimiser: torch.optim.Adam (default, non-fused kernel, eps 1e-8), ours is the fused Adam kernel:
#    the same update up to float32 rounding. SB3 has one learning rate for both optimisers; the critic's
#    is set by the small subclass harness.outside.SplitLRTD3 (see critic_lr).
#  - Randomness: warm-up actions from the SB3 action space's generator, exploration noise from its own
#    NumPy generator (harness.outside.SeededNormalNoise), target smoothing noise from torch's global
#    generator; ours draws each from its own generators. Curves agree in distribution, not bit for bit.
#  - Time limits: SB3's replay buffer stores `done` but drops it on truncation (handle_timeout_termination),
#    which is our `terminated`: a truncated transition keeps its bootstrap term in both.
#  - No checkpoints: an interrupted run restarts from step 0.
name: sb3_td3
hidden: [256, 256]           # policy_kwargs.net_arch: the same widths for the actor and both critics; ReLU (SB3's default activation_fn), as ours
gamma: 0.99                  # gamma
tau: 0.005                   # tau (Polyak); SB3 updates both targets after each delayed actor step, as ours
actor_lr: 1.0e-4             # learning_rate (SB3's single rate; constant schedule), used by the actor's Adam
critic_lr: 8.0e-4            # the critic's Adam rate: SplitLRTD3._update_learning_rate sets it after SB3 sets every optimiser to learning_rate each train step
expl_noise: 0.1              # action_noise = N(0, 0.1) in SB3's [-1, 1] action units = 0.1 x max_action in env units, as ours; clipped to [-1, 1] (= to the bounds)
l2: 1.0e-4                   # coupled L2 (loss + l2 ||w||^2) as policy_kwargs.optimizer_kwargs = {weight_decay: 2 x l2} for both Adams; like ours it decays biases too
batch_size: 256              # batch_size
buffer_size: 1000000         # buffer_size (SB3 preallocates it, as ours)
policy_delay: 2              # policy_delay: the actor and targets step on every 2nd critic update
target_noise: 0.2            # target_policy_noise, in [-1, 1] action units = 0.2 x max_action, as ours
target_noise_clip: 0.5       # target_noise_clip, in [-1, 1] action units = 0.5 x max_action, as ours
train_freq: 1                # SB3 only: env steps per rollout, (1, "step"); must be 1 (our protocol: one update per env step, evaluations at exact steps)
gradient_steps: 1            # SB3 only: updates per rollout; 1 = ours
