"""Success envs: when an episode counts as a success, when a run counts as solved, and when a solved run may stop.

An env config says it with two optional keys (no key: the env has no notion of success, and none of this applies):

    env.success: terminated | is_success
        terminated  an episode succeeds if the env ends it before its time limit (MountainCar's flag: reaching the goal
                    is its only termination)
        is_success  an episode succeeds if its last step's info["is_success"] is true (Gymnasium's and Stable-Baselines3's
                    success flag; DeepSea's wrapper sets it when the episode found the treasure)

    env.solved: {fraction: F, stop_after_greedy_successes: K, after_warmup: W}
        bsuite's "solved": a run is solved at the first training episode e at which more than F of its e episodes so far
        succeeded (bsuite's DeepSea: F = 0.1, `avg_bad_episodes < 0.9`). With K (optional), a solved run stops once its
        greedy policy has succeeded in every episode of K evaluations in a row: its compute goes to the runs still
        searching, and it counts as solved at the episode it solved. With W: true (optional, default false), the rule is
        checked only at episodes that end after the warm-up (step > start_steps): the warm-up's episodes still count in
        the fraction, but a run cannot be declared solved by the luck of its uniformly random warm-up actions (at DeepSea
        depth 4 that luck alone solves a run with probability 0.60 within 1,000 episodes; checked after a 100-episode
        warm-up, 0.12). Needs env.success.

A success env's run writes success_rate into evaluations.csv and, once finished, into meta.json: `success_episodes`
(the 1-based index of every training episode that succeeded: the raw record the solve metrics are recomputed from),
`first_success_step`, `train_successes`, `success_rule`, and with env.solved `solved_episode` (null: not solved within
the budget) and `stopped_solved` (the step it stopped at; null: it trained to total_steps).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from algorithms.config import ConfigError

RULES = {
    "terminated": "an episode succeeds if the env terminates it before its time limit",
    "is_success": "an episode succeeds if its last step's info['is_success'] is true",
}
SOLVED_KEYS = ("fraction", "stop_after_greedy_successes", "after_warmup")


def success_rule(cfg: Mapping) -> str | None:
    """`env.success` of a config (None: the env has no success notion); any other value than RULES is refused."""
    rule = (cfg.get("env") or {}).get("success")
    if rule is not None and rule not in RULES:
        allowed = "; ".join(f"{name} ({text})" for name, text in RULES.items())
        raise ConfigError(f"env.success={rule!r}: allowed is {' or '.join(RULES)} ({allowed}), or no key")
    return rule


def succeeded(rule: str, terminated: bool, info: Mapping | None) -> bool:
    """Whether an episode that ended with (`terminated`, last step's `info`) is a success by `rule`."""
    if rule == "terminated":
        return bool(terminated)
    return bool((info or {}).get("is_success", False))


@dataclass(frozen=True)
class SolvedRule:
    fraction: float
    stop_after: int | None  # K greedy successes in a row after solving stop the run; None: never stop early
    after_warmup: bool = False  # checked only at episodes ending after start_steps (the warm-up's luck cannot solve a run)


def solved_rule(cfg: Mapping) -> SolvedRule | None:
    """`env.solved` of a config, checked: a fraction in [0, 1), a whole K >= 1 if given, after_warmup a boolean if given,
    and env.success set."""
    solved = (cfg.get("env") or {}).get("solved")
    if solved is None:
        return None
    if not isinstance(solved, Mapping) or set(solved) - set(SOLVED_KEYS) or "fraction" not in solved:
        raise ConfigError(f"env.solved={solved!r}: allowed is a mapping with fraction (0 <= F < 1) and optionally "
                          "stop_after_greedy_successes (a whole number >= 1) and after_warmup (true or false)")
    fraction, k, after = solved["fraction"], solved.get("stop_after_greedy_successes"), solved.get("after_warmup", False)
    _check_solved_values(fraction, k, after)
    if success_rule(cfg) is None:
        raise ConfigError("env.solved: needs env.success (terminated or is_success): solving counts successful episodes")
    return SolvedRule(float(fraction), k, after)


def _check_solved_values(fraction, k, after) -> None:
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 <= fraction < 1:
        raise ConfigError(f"env.solved.fraction={fraction!r}: allowed is a number with 0 <= fraction < 1")
    if k is not None and (isinstance(k, bool) or not isinstance(k, int) or k < 1):
        raise ConfigError(f"env.solved.stop_after_greedy_successes={k!r}: allowed is a whole number >= 1, or no key")
    if not isinstance(after, bool):
        raise ConfigError(f"env.solved.after_warmup={after!r}: allowed is true or false, or no key")


@dataclass
class SuccessLog:
    """A trial's record of its training episodes' successes (its checkpoint carries it; see the module docstring)."""

    rule: str
    solved: SolvedRule | None = None
    success_episodes: list[int] = field(default_factory=list)
    first_success_step: int | None = None
    solved_episode: int | None = None
    unlisted: int = 0  # successes a checkpoint from before `success_episodes` counted without listing them
    warmup_steps: int = 0  # start_steps: with solved.after_warmup, only episodes ending after it are checked


    def end_episode(self, episode: int, step: int, terminated: bool, info: Mapping | None) -> None:
        """Episode `episode` (1-based) ended at `step`."""
        if succeeded(self.rule, terminated, info):
            self.success_episodes.append(episode)
            if self.first_success_step is None:
                self.first_success_step = step
        if self.solved is None or self.solved_episode is not None or (self.solved.after_warmup and step <= self.warmup_steps):
            return
        if len(self.success_episodes) > self.solved.fraction * episode:
            self.solved_episode = episode

    def may_stop(self, evaluations: list[dict], success_column: str) -> bool:
        """Solved, and the greedy policy succeeded in every episode of the last K evaluations."""
        if self.solved is None or self.solved.stop_after is None or self.solved_episode is None:
            return False
        last = evaluations[-self.solved.stop_after:]
        return len(last) == self.solved.stop_after and all(row[success_column] >= 1.0 for row in last)

    def state(self) -> dict:
        state = {"first_success_step": self.first_success_step, "train_successes": len(self.success_episodes) + self.unlisted,
                 "solved_episode": self.solved_episode}
        return state if self.unlisted else {**state, "success_episodes": list(self.success_episodes)}

    def load(self, state: Mapping) -> None:
        """From a checkpoint's state; a checkpoint written before `success_episodes` existed carries only the first step."""
        self.success_episodes = list(state.get("success_episodes") or [])
        self.unlisted = 0 if "success_episodes" in state else int(state.get("train_successes") or 0)
        self.first_success_step = state.get("first_success_step")
        self.solved_episode = state.get("solved_episode")

    def finished_fields(self, stopped_at: int | None) -> dict:
        listed = list(self.success_episodes) if not self.unlisted else None  # null: not every success is listed
        fields = {"first_success_step": self.first_success_step, "train_successes": len(self.success_episodes) + self.unlisted,
                  "success_rule": self.rule, "success_episodes": listed}
        if self.solved is not None:
            fields.update(solved_episode=self.solved_episode, stopped_solved=stopped_at)
        return fields


def end_step(config: Mapping, meta: Mapping | None, total_steps: int) -> int:
    """The step a finished run's evaluations must reach: total_steps, or the step it stopped at once solved (only where its
    config lets a solved run stop, and meta.json says it did)."""
    stopped = (meta or {}).get("stopped_solved")
    rule = solved_rule(config) if config else None
    if stopped is None or rule is None or rule.stop_after is None:
        return int(total_steps)
    return int(stopped)
