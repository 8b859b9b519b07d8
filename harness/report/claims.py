"""Claims are data: each experiment yaml lists its claims, and a report decides each one by the test it names.

A claim (an entry of `claims:` in the yaml):

    id:        its name in the report and the Holm family ("1", "3b")
    text:      the sentence it claims ("A beats B")
    test:      how it is decided: a test of the report kind (`TESTS` of its module; e.g. `rank`, the exact rank test)
    metric:    what is compared (a metric of the report kind, e.g. `score`)
    a, b:      the two variants, by their keys in `variants:` (never by a label's prefix); a claim says a beats b
    direction: greater (a > b, the default) or less (a < b)
    envs:      the envs it pools: `shared` (every env both ran on, the default) or a list
    a_base, b_base, panel, labels, meaning, separation: what some tests take (see each test)

`checks:` entries have the same form and are decided the same way, outside the Holm family (an outside reference, not a
claim). A report kind decides its claims with `decide(claims, tests, data)`: each test returns its lines and the p-values
it adds to the family, and `holm` adjusts over the family exactly as `sections.holm_lines` does.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from algorithms.config import ConfigError

from .. import experiment as experiments

PAIR_KEYS = ("a", "b", "a_base", "b_base")
DIRECTIONS = ("greater", "less")
ENDS = ("largest", "smallest")  # a side named by its place on a panel's axis, not by key


@dataclass
class Decision:
    """A claim's lines in the report and the p-values it adds to the report's Holm family (key -> p; none when undecided
    for want of runs, or when its test is not a p-value test)."""

    lines: list[str]
    family: dict[str, float] = field(default_factory=dict)


Test = Callable[[Mapping, object], Decision]


def title(claim: Mapping) -> str:
    """`(1) A beats B`: how the report names a claim (its id, then its text)."""
    return f"({claim['id']}) {claim['text']}"


def decide(claims, tests: Mapping[str, Test], data) -> tuple[list[str], dict[str, float]]:
    """Every claim decided by its test, in the yaml's order: (their lines, the Holm family they make)."""
    lines: list[str] = []
    family: dict[str, float] = {}
    for claim in claims or []:
        d = tests[claim.get("test", "rank")](claim, data)
        lines += d.lines
        family.update(d.family)
    return lines, family


def flip(verdict: str, claim: Mapping) -> str:
    """A test's verdict on "a > b" read in the claim's direction (`less`: a claim that a scores lower)."""
    if claim.get("direction", "greater") == "greater":
        return verdict
    return {"supported": "contradicted", "contradicted": "supported"}.get(verdict, verdict)


# --- checks the plan runs before any work --------------------------------------------------------------------------------
def _where(experiment: str, i: int, section: str) -> str:
    return f"{experiments.where(experiment)}: {section}[{i}]"


def check(experiment: str, claims, section: str, tests: Mapping[str, Test], metrics: tuple[str, ...],
          variants: Mapping[str, list[str]], elsewhere: Callable[[str], bool]) -> None:
    """Each claim names a test and a metric of its report kind, a known direction, and variants of its experiment.
    `variants`: the claim's experiment's variants at this budget, by experiment (a panels report has several); a key that
    is a variant at another budget only (`elsewhere`) is allowed: the claim is then "not run at this budget"."""
    for i, claim in enumerate(claims or []):
        where = _where(experiment, i, section)
        _check_names(claim, where, tests, metrics)
        panel = claim.get("panel")
        if panel is not None and panel not in variants:
            raise ConfigError(f"{where}.panel={panel!r}: not an experiment of this report; allowed are {', '.join(variants)}")
        known = variants[panel] if panel is not None else {k: v for vs in variants.values() for k, v in vs.items()}
        for key in PAIR_KEYS:
            _check_variant(claim.get(key), f"{where}.{key}", known, elsewhere)


def _check_names(claim: Mapping, where: str, tests: Mapping[str, Test], metrics: tuple[str, ...]) -> None:
    """A claim's test, metric (or metrics) and direction: names its report kind knows."""
    test = claim.get("test", "rank")
    if test not in tests:
        raise ConfigError(f"{where}.test={test!r}: unknown test for this report; allowed are {', '.join(tests)}")
    if claim.get("metric") is not None and claim.get("metric") not in metrics:
        raise ConfigError(f"{where}.metric={claim.get('metric')!r}: unknown metric for this report; allowed are {', '.join(metrics)}")
    bad = [m for m in claim.get("metrics") or [] if m not in metrics]
    if bad:
        raise ConfigError(f"{where}.metrics: {bad[0]!r} is not a metric of this report; allowed are {', '.join(metrics)}")
    if claim.get("direction", "greater") not in DIRECTIONS:
        raise ConfigError(f"{where}.direction={claim.get('direction')!r}: allowed are {', '.join(DIRECTIONS)}")


def _check_variant(value, where: str, known: Mapping, elsewhere: Callable[[str], bool]) -> None:
    """A claim's side: a variant key of its experiment (at this budget or another), or an end of its panel's axis."""
    if value is None:
        return
    if not isinstance(value, str):
        if value.get("end") not in ENDS:
            raise ConfigError(f"{where}: allowed is a variant key or {{end: largest}} / {{end: smallest}} (an end of the panel's axis)")
        return
    if value not in known and not elsewhere(value):
        raise ConfigError(f"{where}={value!r}: not a variant of the experiment; variants are {', '.join(known)}")
