"""Environments of our own, outside the harness: each module registers its Gymnasium ids when imported, so an env config
names one as `module:Id` (`env.id: environments.deep_sea:DeepSea-10-v0`) and the harness imports it before `gym.make`."""
