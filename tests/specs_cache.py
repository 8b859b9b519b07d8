"""`harness.runner.expand` for tests that write synthetic runs: each distinct call composed once per test session.

Composing one trial's config costs ~0.3 s (Hydra; ~0.7 s on busy cores), and a synthetic fig2 at 5 seeds is 20 of them,
so tests that only need the specs of the trials they fake spent most of their time composing the same configs again.
A composed config depends on its out folder only through `run_dir` (see `test_a_cached_expand_is_expand`): the specs
are composed once against a placeholder folder and rebased onto the caller's, each call getting its own deep copy.

Use it only where expand is the set-up, not the thing tested; the cache key holds the variables that change what
composes (an extra conf folder, plugins), and a test that edits the shipped conf files must call harness's own.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
from pathlib import Path

from harness import runner

_PLACEHOLDER = Path("/specs-cache-placeholder/out")
_ENV_KEYS = ("HARNESS_EXTRA_CONF", "ALGORITHMS_PLUGINS")


@functools.cache
def _composed(targets: tuple[str, ...], budget: str, seeds: int | None, extra: tuple[str, ...], env: tuple) -> tuple:
    return tuple(runner.expand(list(targets), budget, _PLACEHOLDER, seeds, list(extra)))


def expand(targets: list[str], budget: str, out: Path, seeds: int | None = None, extra: list[str] = ()) -> list[runner.TrialSpec]:
    """What `harness.runner.expand(targets, budget, out, seeds, extra)` returns, from the session's cache."""
    specs = _composed(tuple(targets), budget, seeds, tuple(extra), tuple(os.environ.get(k) for k in _ENV_KEYS))
    rebased = []
    for spec in specs:
        config = copy.deepcopy(spec.config)
        config["run_dir"] = str(Path(out) / Path(config["run_dir"]).relative_to(_PLACEHOLDER))
        rebased.append(dataclasses.replace(spec, config=config))
    return rebased
