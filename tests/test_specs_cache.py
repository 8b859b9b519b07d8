"""tests/specs_cache.py's expand is harness.runner.expand: the same specs, field by field, wherever the out folder is."""

from __future__ import annotations

from harness import runner
from tests import specs_cache


def test_a_cached_expand_is_expand(tmp_path):
    for out in (tmp_path / "a", tmp_path / "b" / "deeper"):
        for targets, budget, seeds, extra in ((["fig2"], "smoke", 1, ()), (["explore"], "smoke", 1, ("eval_episodes=4",))):
            assert specs_cache.expand(targets, budget, out, seeds, list(extra)) == runner.expand(targets, budget, out, seeds, list(extra))
    first = specs_cache.expand(["fig2"], "smoke", tmp_path, 1)
    first[0].config["algo"]["tau"] = -1.0  # a test's edit of its specs reaches no other test's
    assert specs_cache.expand(["fig2"], "smoke", tmp_path, 1)[0].config["algo"]["tau"] != -1.0
