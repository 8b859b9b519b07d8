"""Search spaces, looked up by name. A space turns an Optuna trial into Hydra overrides of one config.

Each space names the base config it sweeps from (the paper's Fig. 3 settings), the points enqueued
before any sampling, and whether it is a grid (every point once, no pruning).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from algorithms.config import ConfigError

N_GRID = (1, 2, 5, 10, 20)
BETA_RANGE = (1e-9, 1e-2)
GOOD_START_BETA = 1e-6  # the paper: "a value of 1e-6 is a good start"


@dataclass(frozen=True)
class Space:
    name: str
    title: str
    param: str  # what the report puts on its x axis
    base: tuple[str, ...]  # overrides every trial starts from
    grid: tuple | None = None  # a grid space runs each point once, in this order
    default_pruner: str = "median"
    options: dict = field(default_factory=dict)

    # the user attributes that choose a point (an enqueued beta = 0), carried when an interrupted trial is queued again
    enqueue_attrs = ("fixed_beta",)

    def initial_points(self, n_trials: int) -> list[dict]:
        """Trials enqueued when the study is created: {"params": ..., "user_attrs": ...} each.
        (A grid's points are enqueued by `grid_points`, on every launch, so a grown study gets the rest.)"""
        if self.name == "beta":  # beta = 0 first (no penalty); it is outside a log range, so it is not an Optuna param
            return [{"params": {}, "user_attrs": {"fixed_beta": 0.0}}]
        return []

    def grid_points(self, n_trials: int) -> list[dict]:
        return [{"params": {"n_heads": v}, "user_attrs": {}} for v in (self.grid or ())[:n_trials]]

    def suggest(self, trial) -> tuple[float, list[str]]:
        """(the swept value, the overrides of this trial)."""
        if self.name == "beta":
            if "fixed_beta" in trial.user_attrs:
                value = float(trial.user_attrs["fixed_beta"])
            else:
                low, high = self.options["beta_range"]
                value = trial.suggest_float("beta", low, high, log=True)
            trial.set_user_attr("beta", value)
            return value, [f"algo.beta={value!r}"]
        value = trial.suggest_categorical("n_heads", list(self.grid))
        trial.set_user_attr("n_heads", value)
        return value, [f"algo.n_heads={value}"]


def get_space(name: str, beta_range: tuple[float, float] | None = None) -> Space:
    if name == "beta":
        low, high = beta_range or BETA_RANGE
        if not (0 < low < high < float("inf")):
            raise ConfigError(f"--beta-range={low:g} {high:g}: allowed is 0 < low < high < inf (a log-uniform range; beta = 0 is always tried first)")
        return Space("beta", "Potential penalty beta (Multi-TD3, N = 5)", "beta", ("algo=multi_td3", "algo.n_heads=5"),
                     options={"beta_range": (float(low), float(high))})
    if name == "n":
        if beta_range is not None:
            raise ConfigError("--beta-range: only the beta sweep has a beta range")
        return Space("n", "Degree of bootstrapping N (Multi-TD3)", "n_heads", ("algo=multi_td3",), grid=N_GRID, default_pruner="none")
    raise ConfigError(f"sweep={name!r}: unknown sweep; known are {', '.join(SPACES)}")


SPACES = ("beta", "n")
