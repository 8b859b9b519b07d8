# The Stable-Baselines3 reference cases of `python -m harness bench` (`harness.bench.bench_sb3`), timed beside ours in the
# same rounds when stable-baselines3 is installed (pip install -e '.[bench]'), fp32 only. In this order, by label (the
# `case` of bench.json and the report): `class` is the stable_baselines3 class, `net_arch` its policy's hidden widths, and
# every other key goes to the class as given (each beside SB3's own `learning_starts=1000, train_freq=1,
# gradient_steps=1, buffer_size=100_000`, which bench_sb3 passes to both).
# Not under conf/reference: that folder holds the normalisation references an experiment names (`normalisation: <name>`).
cases:
  SB3 TD3:
    class: TD3
    net_arch: [256, 256]      # set B, as our TD3
    batch_size: 256
    policy_delay: 2
  SB3 DDPG:
    class: DDPG
    net_arch: [512, 256]      # set A widths; SB3's critic concatenates (s, a) at the input
    batch_size: 128
