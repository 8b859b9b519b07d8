"""bsuite's DeepSea (Osband et al., "Behaviour Suite for Reinforcement Learning", 2019) as a Gymnasium env with a Box
action, so that the continuous-control agents here can play it. bsuite's own `DeepSea` class runs underneath: its
dynamics, move cost, reward and per-cell action mapping are bsuite's, unchanged; this module only translates.

The task: an N x N grid; the agent starts top left and falls one row per step (N steps an episode, always ended by the
env). In each cell it picks one of two actions; which of them moves right (the other moves left) is drawn once per
cell from `mapping_seed` (bsuite's sweep uses 42; so do we, the same mapping for every seed). Moving right costs
0.01 / N; only moving right in the bottom-right cell pays +1, so the one rewarding episode is N rights in a row (a
return of 0.99), and every other episode's return is at most 0. Random actions find it with probability 2^-N per
episode: dithering exploration needs about 2^N episodes, deep exploration polynomially many.

The translation:
- observation: bsuite's one-hot N x N grid, flattened to N * N float32 in [0, 1] (all zeros after the last step);
- action: Box(-1, 1, (1,)); a[0] >= 0 is bsuite's action 1, a[0] < 0 its action 0;
- reward: bsuite's; terminated at the N-th step (bsuite's episode end), never truncated by the env itself (the
  registered TimeLimit of N steps coincides with it);
- info["is_success"] at the last step: whether the episode found the treasure (bsuite's `denoised_return` grew by 1),
  Gymnasium's and Stable-Baselines3's convention for a success flag. The harness reads it with `env.success: is_success`.

Ids: `DeepSea-<N>-v0` for N = 1 .. 64, deterministic (bsuite's default), unscaled move cost 0.01, randomised actions.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from bsuite.environments.deep_sea import DeepSea as BsuiteDeepSea

MAPPING_SEED = 42  # bsuite's deep_sea sweep (bsuite/experiments/deep_sea/sweep.py): one action mapping for every run
MAX_SIZE = 64


class DeepSeaEnv(gym.Env):
    """bsuite's DeepSea of size `size`, behind Gymnasium's API (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, size: int, mapping_seed: int = MAPPING_SEED):
        self.size = int(size)
        self.mapping_seed = mapping_seed
        self.bsuite = BsuiteDeepSea(size=self.size, deterministic=True, randomize_actions=True, seed=mapping_seed,
                                    mapping_seed=mapping_seed)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (self.size * self.size,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._found_before = 0.0

    @staticmethod
    def discrete_action(action) -> int:
        """bsuite's action for a Box action: 1 where a[0] >= 0, else 0."""
        return int(np.asarray(action, dtype=np.float32).reshape(-1)[0] >= 0.0)

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)  # the deterministic env draws nothing: the seed only seeds Gymnasium's np_random
        timestep = self.bsuite.reset()
        self._found_before = self.bsuite.bsuite_info()["denoised_return"]
        return timestep.observation.reshape(-1).copy(), {}

    def step(self, action):
        timestep = self.bsuite.step(self.discrete_action(action))
        terminated = bool(timestep.last())
        info = {}
        if terminated:
            info["is_success"] = bool(self.bsuite.bsuite_info()["denoised_return"] > self._found_before)
        return timestep.observation.reshape(-1).copy(), float(timestep.reward), terminated, False, info


def register(max_size: int = MAX_SIZE) -> None:
    for n in range(1, max_size + 1):
        env_id = f"DeepSea-{n}-v0"
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=DeepSeaEnv, kwargs={"size": n}, max_episode_steps=n)


register()
