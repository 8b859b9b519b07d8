"""The names of the outside references (Stable-Baselines3's TD3), importable without torch: a report that only needs to
know whether a variant is one reads them here (`harness.outside_config` holds their schemas, and imports torch)."""

OUTSIDE_ALGOS = ("sb3_td3",)
