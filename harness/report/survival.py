"""Time to solve DeepSea, as survival data: when a run is solved, how runs of two variants compare, what chance would do.

DeepSea (Osband et al. 2019, bsuite) is an N x N grid walked from the top row down, one row per step, each step left or
right; only the episode whose N actions are all "right" finds the treasure. A uniformly random agent finds it with
probability 2^-N per episode, independently of other episodes.

The solved rule for one run: after e episodes (counted from 1) of which found_e found the treasure, the run is solved at
the first e with found_e / e > fraction (strictly; bsuite's fraction is 0.1, its "(e - found_e) / e < 0.9"). A run that
never meets the rule within its budget of E episodes is censored at E: it was not solved in E episodes, and what it would
have done later is unknown. Each run is thus a time to event (episodes to solve) with an event flag (True = solved then,
False = censored then), and the variants are compared as survival curves, where "surviving" t episodes means "not yet
solved after t episodes":

- `solve_episode`, `first_success_episode`: a run's time to event from the episodes that found the treasure.
- `kaplan_meier`: the survival curve of one variant's runs (`counts.kaplan_meier`, re-exported: one owner).
- `logrank_statistic`, `logrank_test`: do the runs of variant a get solved sooner than those of b? A permutation test of
  the log-rank statistic, exact (every relabelling of the pooled runs) when there are few enough relabellings.
- `fisher_one_sided` (`counts`', re-exported), `fisher_power`, `detectable_rate`: the cruder "solved within the budget or not" comparison, its
  power, and the smallest solve rate it would detect.
- `random_agent_find_probability`, `random_agent_solve_probability`: what a uniformly random agent achieves, the floor.
- `half_solve_depth`: the depth at which a variant's fraction of solved runs first drops below one half.

Pure functions of numbers and arrays: numpy, scipy and the standard library only, no I/O.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np
import scipy.stats

from .counts import fisher_one_sided, kaplan_meier, survival_data  # the one owner of these (the explore report's too)

__all__ = ["ALTERNATIVES", "BELOW_AT_SMALLEST", "INTERPOLATED", "NOT_BELOW", "SOLVE_FRACTION", "TIE_TOLERANCE", "detectable_rate",
           "first_success_episode", "fisher_one_sided", "fisher_power", "half_solve_depth", "kaplan_meier", "logrank_scores",
           "logrank_statistic", "logrank_test", "logrank_variance", "random_agent_find_probability", "random_agent_solve_probability",
           "solve_episode"]

SOLVE_FRACTION = 0.1  # bsuite's rule: solved once more than a tenth of the episodes so far found the treasure
TIE_TOLERANCE = 1e-9  # permutation statistics this close to the observed one count as "at least as extreme"
ALTERNATIVES = ("greater", "less", "two-sided")
INTERPOLATED = "interpolated"
BELOW_AT_SMALLEST = "below at the smallest depth"
NOT_BELOW = "not below within the depths"
_CHUNK = 20_000  # relabellings scored at a time (bounds the memory of the permutation matrices)


# ---- one run: episodes that found the treasure -> time to solve --------------------------------------------------------

def _success_array(success_episodes: Sequence[int]) -> np.ndarray:
    episodes = np.asarray(success_episodes, dtype=np.int64).reshape(-1)
    if episodes.size and (episodes[0] < 1 or np.any(np.diff(episodes) <= 0)):
        raise ValueError("success episodes must be 1-based, strictly increasing episode indices")
    return episodes


def solve_episode(success_episodes: Sequence[int], budget_episodes: int, fraction: float = SOLVE_FRACTION,
                  after: int = 0) -> int | None:
    """The episode at which a run is solved: the first episode e (1-based, after < e <= `budget_episodes`) at which the
    number of episodes 1..e that found the treasure, divided by e, exceeds `fraction` (strictly). None if no such e
    exists: the run is censored at the budget. `success_episodes`: the sorted 1-based indices of the episodes that found
    it. `after`: the episodes 1..after (the warm-up, with `env.solved.after_warmup`) count in the fraction but are not
    checked; 0 checks from episode 1 (bsuite's rule).

    Only e0 = after + 1 and the success episodes after it need checking. Write r(e) = found_e / e. Between two successes
    found_e is constant while e grows, so r falls. Let e > e0 be the first checked episode with r(e) > fraction >= 0 and
    suppose no success happened at e. Then found_e > 0 (else r(e) = 0), found_{e-1} = found_e, and r(e-1) = found_e /
    (e-1) > found_e / e > fraction with e - 1 >= e0 checked: e was not the first, a contradiction. So e is e0 or a
    success episode: the i-th success s_i has found = i, and the answer is e0 if r(e0) > fraction, else the first s_i
    in (e0, budget] with i / s_i > fraction. (The division is correctly rounded, so when i / s_i equals the fraction
    exactly, e.g. 1 / 10 against 0.1, both round to the same double and the strict test is False, as it should.)
    """
    if not 0 <= fraction < 1:
        raise ValueError(f"fraction={fraction}: must be in [0, 1)")
    if after < 0:
        raise ValueError(f"after={after}: must be >= 0")
    episodes = _success_array(success_episodes)
    episodes = episodes[episodes <= budget_episodes]
    first = after + 1
    if first > budget_episodes:
        return None
    if np.count_nonzero(episodes <= first) / first > fraction:
        return first
    found = np.arange(1, episodes.size + 1)
    hits = np.nonzero((episodes > first) & (found / episodes > fraction))[0]
    return int(episodes[hits[0]]) if hits.size else None


def first_success_episode(success_episodes: Sequence[int]) -> int | None:
    """The first episode (1-based) that found the treasure; None if none did."""
    episodes = _success_array(success_episodes)
    return int(episodes[0]) if episodes.size else None


# ---- one variant: Kaplan-Meier ------------------------------------------------------------------------------------------

def _risk_table(times: np.ndarray, events: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct event times (increasing), the runs at risk at each (time >= it: a run censored at an event time still
    counts as at risk then) and the events at each."""
    event_times, deaths = np.unique(times[events], return_counts=True)
    at_risk = times.size - np.searchsorted(np.sort(times), event_times, side="left")
    return event_times, at_risk, deaths


# ---- two variants: the log-rank statistic and its permutation test ------------------------------------------------------

def logrank_scores(times, events) -> np.ndarray:
    """Each pooled run's contribution to the log-rank statistic, whichever group it is labelled: its event flag (1 or 0)
    minus the pooled Nelson-Aalen cumulative hazard at its time, H(t_i) = sum over event times t_j <= t_i of d_j / n_j.

    Why: sum_j (O_a,j - n_a,j d_j / n_j) counts each run of a once as an event (O) and, for every event time t_j it was at
    risk at (t_j <= its time), once as d_j / n_j of expected events (E); so O_a - E_a = sum over runs of a of score_i. The
    scores depend on the pooled runs only, so every relabelling's statistic is a sum of n_a of them."""
    t, e = survival_data(times, events)
    event_times, at_risk, deaths = _risk_table(t, e)
    hazard = np.concatenate([[0.0], np.cumsum(deaths / at_risk)])
    return e.astype(float) - hazard[np.searchsorted(event_times, t, side="right")]


def _group_array(group, size: int) -> np.ndarray:
    g = np.asarray(group).reshape(-1)
    if g.size != size or (g.dtype != bool and not np.isin(g, (0, 1)).all()):
        raise ValueError(f"group must be {size} booleans (True = group a)")
    return g.astype(bool)


def logrank_statistic(times, events, group) -> float:
    """The log-rank statistic of group a (`group` True) against the rest: over the distinct event times t_j of the pooled
    runs, sum of (O_a,j - E_a,j), where O_a,j is the number of a's runs solved at t_j and E_a,j = n_a,j d_j / n_j the number
    expected under the null that labels do not matter (n_a,j of a's runs at risk among the n_j at risk, d_j solved then).
    Positive: a's runs are solved sooner than chance would have it."""
    t, e = survival_data(times, events)
    a = _group_array(group, t.size)
    event_times, at_risk, deaths = _risk_table(t, e)
    at_risk_a = (t[a][:, None] >= event_times[None, :]).sum(axis=0)
    observed_a = (t[a & e][:, None] == event_times[None, :]).sum(axis=0)
    return float(np.sum(observed_a - at_risk_a * deaths / at_risk))


def logrank_variance(times, events, group) -> float:
    """The hypergeometric variance of the log-rank statistic given the risk sets: over the distinct event times,
    sum of n_a,j n_b,j d_j (n_j - d_j) / (n_j^2 (n_j - 1)) (a term with n_j = 1 is 0)."""
    t, e = survival_data(times, events)
    a = _group_array(group, t.size)
    event_times, at_risk, deaths = _risk_table(t, e)
    at_risk_a = (t[a][:, None] >= event_times[None, :]).sum(axis=0)
    at_risk_b = at_risk - at_risk_a
    terms = at_risk_a * at_risk_b * deaths * (at_risk - deaths) / (at_risk**2 * np.maximum(at_risk - 1, 1))
    return float(np.sum(terms))


def _extreme(stats: np.ndarray, observed: float, alternative: str) -> np.ndarray:
    """Which statistics are at least as extreme as the observed one, in the direction of `alternative`."""
    if alternative == "greater":
        return stats >= observed - TIE_TOLERANCE
    if alternative == "less":
        return stats <= observed + TIE_TOLERANCE
    return np.abs(stats) >= abs(observed) - TIE_TOLERANCE


def _exact_count(scores: np.ndarray, n_a: int, observed: float, alternative: str) -> int:
    """Of all C(n, n_a) ways to choose group a among the n pooled runs, how many give a statistic as extreme."""
    combos = itertools.combinations(range(scores.size), n_a)
    count = 0
    while chunk := list(itertools.islice(combos, _CHUNK)):
        count += int(_extreme(scores[np.array(chunk)].sum(axis=1), observed, alternative).sum())
    return count


def _monte_carlo_count(scores: np.ndarray, n_a: int, observed: float, alternative: str, draws: int, seed: int) -> int:
    """Of `draws` random choices of group a (each uniform over the C(n, n_a) choices), how many give a statistic as extreme."""
    rng = np.random.default_rng(seed)
    count = 0
    for start in range(0, draws, _CHUNK):
        keys = rng.random((min(_CHUNK, draws - start), scores.size))
        chosen = np.argpartition(keys, n_a - 1, axis=1)[:, :n_a]  # the n_a smallest of n iid keys: a uniform subset (n_b >= 1)
        count += int(_extreme(scores[chosen].sum(axis=1), observed, alternative).sum())
    return count


def _pooled(times_a, events_a, times_b, events_b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ta, ea = survival_data(times_a, events_a)
    tb, eb = survival_data(times_b, events_b)
    if ta.size < 1 or tb.size < 1:
        raise ValueError(f"{ta.size} v {tb.size} runs: need at least one run a side")
    group = np.concatenate([np.ones(ta.size, bool), np.zeros(tb.size, bool)])
    return np.concatenate([ta, tb]), np.concatenate([ea, eb]), group


def _z_score(statistic: float, variance: float) -> float:
    return statistic / math.sqrt(variance) if variance > 0 else math.nan


def logrank_test(times_a, events_a, times_b, events_b, alternative: str = "greater", exact_limit: int = 200_000,
                 draws: int = 100_000, seed: int = 0) -> dict:
    """Permutation log-rank test of two variants' times to solve (`events` True = solved then, False = censored then).

    statistic: `logrank_statistic` of a, O_a - E_a (observed minus expected solved runs of a under the null that the labels
    do not matter). alternative "greater": a solves sooner (O_a - E_a larger than under the null); "less": a solves later;
    "two-sided": |O_a - E_a| larger. p: the fraction of relabellings (the labels permuted among the pooled runs) whose
    statistic is at least as extreme as the observed one, ties within 1e-9 counted as extreme. Exact when there are at most
    `exact_limit` relabellings, C(n_a + n_b, n_a), all counted (the observed among them); else Monte Carlo over `draws`
    random relabellings (numpy default_rng(seed)), the observed labelling counted in: p = (1 + #extreme) / (1 + draws).
    z: the statistic over the square root of its hypergeometric variance (`logrank_variance`), the asymptotic normal score
    (the same signed z as scipy.stats.logrank(a, b).statistic, whose "greater"/"less" mean the same as here); nan when the
    variance is 0. No solved run in either group: p = 1 (no evidence either way), method "none", the reason in `note`
    (None otherwise).
    Returns dict(p, statistic, z, variance, alternative, method, n_a, n_b, note)."""
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative={alternative!r}: one of {ALTERNATIVES}")
    times, events, group = _pooled(times_a, events_a, times_b, events_b)
    n_a, n_b = int(group.sum()), int((~group).sum())
    scores = logrank_scores(times, events)
    observed = float(scores[group].sum())
    variance = logrank_variance(times, events, group)
    out = dict(statistic=observed, z=_z_score(observed, variance), variance=variance, alternative=alternative, n_a=n_a, n_b=n_b, note=None)
    if not events.any():
        return out | dict(p=1.0, method="none", note="no solved run in either group: p = 1")
    if math.comb(n_a + n_b, n_a) <= exact_limit:
        p = _exact_count(scores, n_a, observed, alternative) / math.comb(n_a + n_b, n_a)
        return out | dict(p=p, method="exact permutation")
    count = _monte_carlo_count(scores, n_a, observed, alternative, draws, seed)
    return out | dict(p=(1 + count) / (1 + draws), method=f"Monte Carlo permutation ({draws} draws, seed {seed})")


# ---- solved within the budget or not: Fisher's exact test and its power -------------------------------------------------

@lru_cache(maxsize=64)
def _rejections(n_a: int, n_b: int, alpha: float) -> np.ndarray:
    """[x_a, x_b] True where `fisher_one_sided(x_a, n_a, x_b, n_b) <= alpha`."""
    return np.array([[fisher_one_sided(xa, n_a, xb, n_b) <= alpha for xb in range(n_b + 1)] for xa in range(n_a + 1)])


def fisher_power(n_a: int, n_b: int, p_a: float, p_b: float, alpha: float = 0.05) -> float:
    """The exact power of `fisher_one_sided` at level `alpha` when each of a's n_a runs is solved with probability p_a and
    each of b's n_b with p_b, independently: the sum over all outcomes (x_a, x_b) whose p-value is <= alpha of
    Binomial(n_a, p_a).pmf(x_a) * Binomial(n_b, p_b).pmf(x_b)."""
    if not (0 <= p_a <= 1 and 0 <= p_b <= 1 and 0 < alpha < 1):
        raise ValueError(f"p_a={p_a}, p_b={p_b}, alpha={alpha}: probabilities in [0, 1], alpha in (0, 1)")
    pmf_a = scipy.stats.binom.pmf(np.arange(n_a + 1), n_a, p_a)
    pmf_b = scipy.stats.binom.pmf(np.arange(n_b + 1), n_b, p_b)
    return float(pmf_a @ _rejections(n_a, n_b, float(alpha)) @ pmf_b)


def detectable_rate(n_a: int, n_b: int, p_b: float, alpha: float = 0.05, power: float = 0.8) -> float | None:
    """The smallest solve probability p_a of a at which `fisher_power(n_a, n_b, p_a, p_b, alpha)` reaches `power`, found by
    bisection to within 1e-4 (the upper end of the final bracket: a p_a that does reach it); None if even p_a = 1 does not.
    The power grows with p_a (the one-sided Fisher rejection region is an upper set in x_a), so the bisection is sound."""
    if not 0 < power <= 1:
        raise ValueError(f"power={power}: must be in (0, 1]")
    reaches = lambda p_a: fisher_power(n_a, n_b, p_a, p_b, alpha) >= power
    if not reaches(1.0):
        return None
    if reaches(0.0):
        return 0.0
    lo, hi = 0.0, 1.0
    while hi - lo > 1e-4:
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if reaches(mid) else (mid, hi)
    return hi


# ---- the floor: a uniformly random agent --------------------------------------------------------------------------------

def _find_probability_per_episode(depth: int, episodes: int) -> float:
    if depth < 1 or episodes < 0:
        raise ValueError(f"depth={depth}, episodes={episodes}: need depth >= 1 and episodes >= 0")
    return 2.0 ** -depth


def random_agent_find_probability(depth: int, episodes: int) -> float:
    """The probability that a uniformly random agent finds the treasure of a depth-`depth` DeepSea at least once in
    `episodes` episodes: 1 - (1 - 2^-depth)^episodes, computed as -expm1(episodes * log1p(-2^-depth)) so that it stays
    accurate when it is tiny."""
    return float(-math.expm1(episodes * math.log1p(-_find_probability_per_episode(depth, episodes))))


def random_agent_solve_probability(depth: int, episodes: int, fraction: float = SOLVE_FRACTION, after: int = 0) -> float:
    """The exact probability that a uniformly random agent (each episode finds the treasure with probability 2^-depth,
    independently) is solved, by the rule of `solve_episode` (checked only after episode `after`), within `episodes`.

    Dynamic programming over (episode e, treasures found so far c) of the probability of not yet being solved: each
    episode moves mass from c to c + 1 with probability 2^-depth; then, at a checked episode (e > after), the mass at
    counts with c / e > fraction is solved, added to the answer and removed. Up to episode `after` nothing is removed,
    so counts reach at most `after`; a run not yet solved after a checked episode e has c <= fraction * e <= fraction *
    episodes. So counts 0 .. max(after, floor(fraction * episodes)) + 1 suffice: the last one is never reached before
    the check starts and is solved as soon as it is reached after."""
    if not 0 <= fraction < 1:
        raise ValueError(f"fraction={fraction}: must be in [0, 1)")
    if after < 0:
        raise ValueError(f"after={after}: must be >= 0")
    p = _find_probability_per_episode(depth, episodes)
    counts = np.arange(max(min(after, episodes), math.floor(fraction * episodes)) + 2)
    alive = np.zeros(counts.size)
    alive[0] = 1.0
    solved = 0.0
    for e in range(1, episodes + 1):
        alive[1:] = alive[1:] * (1 - p) + alive[:-1] * p  # right side read before the write: the previous episode's mass
        alive[0] *= 1 - p
        if e <= after:
            continue
        done = counts / e > fraction
        solved += float(alive[done].sum())
        alive[done] = 0.0
    return solved


# ---- across depths ------------------------------------------------------------------------------------------------------

def half_solve_depth(depths: Sequence[int], solved_fractions: Sequence[float]) -> tuple[float | None, str]:
    """The depth at which a variant's fraction of solved runs first falls below one half, as (value, kind):

    - (d, "interpolated"): the first depth whose fraction is below 0.5 has a smaller depth before it (whose fraction is
      then at or above 0.5); d is where the straight line between those two points crosses 0.5.
    - (depths[0], "below at the smallest depth"): already below 0.5 at the smallest depth; the crossing is at or before it.
    - (None, "not below within the depths"): never below 0.5; the crossing, if any, is beyond the largest depth.
    Only the first fall counts: a later rise above 0.5 is ignored. `depths` strictly increasing, one fraction each."""
    d = np.asarray(depths, dtype=float).reshape(-1)
    f = np.asarray(solved_fractions, dtype=float).reshape(-1)
    if d.size == 0 or d.shape != f.shape or np.any(np.diff(d) <= 0):
        raise ValueError("need one solved fraction per depth, depths strictly increasing")
    below = np.nonzero(f < 0.5)[0]
    if not below.size:
        return None, NOT_BELOW
    i = int(below[0])
    if i == 0:
        return float(d[0]), BELOW_AT_SMALLEST
    return float(d[i - 1] + (f[i - 1] - 0.5) / (f[i - 1] - f[i]) * (d[i] - d[i - 1])), INTERPOLATED
