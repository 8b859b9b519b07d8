"""Cross-check harness/report/stats.py against rliable 1.2.0 itself (run it with `nox -s crosscheck`, which makes a venv with
rliable==1.2.0, pandas<3, arch==7.2.0, numpy and scipy: no torch, not this project; stats.py and the modules it re-exports
from, exact_tests.py and counts.py, are loaded from their files).

    python tests/crosscheck_rliable.py [CSV ...] [--reps 20000] [--seed 0] [--no-synthetic] [--perturb NAME]

Data sets: two fixed, seeded synthetic ones (always, unless --no-synthetic), and each CSV given (columns algorithm,task,run,score;
every algorithm must have every task, with the same number of runs on each of its tasks).

What is compared, ours (stats.py) against rliable on the same score matrices:
- point estimates: IQM, mean, median, optimality gap (gamma = 1) of every algorithm; P(X > Y) of every ordered pair; the score
  distribution and the average score distribution at 101 thresholds plus every distinct score (ties at tau). Tolerance:
  |ours - rliable| <= 1e-9 * max(|ours|, |rliable|), or <= 1e-12 for values at or near 0.
- 95% percentile CIs, both with --reps bootstrap samples (default 20000; rliable draws from np.random seeded with --seed, we from
  our own Generator, so the endpoints agree only to Monte-Carlo error): the four aggregate metrics of every algorithm, P(X > Y)
  of each consecutive pair in the data set's order, and the score-distribution bands at 21 thresholds. An endpoint passes if
  (a) it is within 2% of the data range of rliable's endpoint (the range of that algorithm's scores for the aggregate metrics,
  1 for P(X > Y) and the profile, which live in [0, 1]), or (b) rliable's endpoint lies between our bootstrap distribution's
  quantiles at levels a - 0.01 and a + 0.01 (a = 0.025 or 0.975). Rule (b) is for statistics whose bootstrap distribution is
  discrete (a profile value is a multiple of 1 / (runs * tasks)): there two correct Monte-Carlo runs can land on neighbouring
  atoms, more than 2% apart; the Monte-Carlo s.d. of an empirical 2.5% level at 20000 samples is about 0.0011, so 0.01 is
  about 6 s.d. of the difference of two such runs.

- exact rank tests (stats.py's `rank_test_tasks`: Mann-Whitney U on one task, the sum of per-task U relabelled within each
  task on several, two-sided) of each consecutive pair. rliable has no counterpart: it gives P(X > Y) and its bootstrap CI
  and no test. So the statistic is checked against rliable's P(X > Y) x m n tasks (point tolerance above), and the p-value
  against scipy's exact Mann-Whitney (one task without ties: equal within the point tolerance) or else against PERM_SAMPLES
  random relabellings within each task, drawn here (pass: within PERM_SE binomial standard errors of ours).

--perturb NAME swaps in a deliberately wrong definition in our module (the check must then exit non-zero):
  iqm: mean of the scores between the 25th and 75th percentiles (not trim_mean); median: median of all scores, not of task
  means; optimality_gap: no clipping at gamma; poi_ties: ties count 0, not 1/2; profile: score >= tau, not > tau;
  unstratified: bootstrap samples draw runs from all tasks pooled (point estimates unchanged, so only the CIs can catch it);
  exact_pooled: the rank test relabels runs across tasks (one pooled Mann-Whitney); exact_ties: the rank test's null
  distribution ignores ties (as scipy's method="exact" does).

Exit status: 0 when everything agrees, 1 when anything differs beyond its tolerance, 2 for bad input.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import sys
import types
from pathlib import Path

import numpy as np

STATS_PATH = Path(__file__).resolve().parents[1] / "harness" / "report" / "stats.py"
PACKAGE = "harness_report_stats"  # a bare package over harness/report: its files without its __init__ (which imports the project)
REL_TOL, ABS_FLOOR = 1e-9, 1e-12
CI_RANGE_FRAC, CI_LEVEL_TOL = 0.02, 0.01
LEVEL = 0.95
PERTURBATIONS = ("iqm", "median", "optimality_gap", "poi_ties", "profile", "unstratified", "exact_pooled", "exact_ties")
PERM_SAMPLES, PERM_SE = 20000, 4.0


def load_stats():
    """stats.py as `PACKAGE.stats`, so that its `from .exact_tests import ...` finds the file beside it (and nothing of
    harness/report/__init__.py runs); in sys.modules, where dataclasses look their module up."""
    package = types.ModuleType(PACKAGE)
    package.__path__ = [str(STATS_PATH.parent)]
    sys.modules[PACKAGE] = package
    return importlib.import_module(f"{PACKAGE}.stats")


def perturb(st, name: str) -> None:
    """Replace one definition in our module by a wrong one (module globals are looked up at call time)."""
    if name == "iqm":
        def wrong_iqm(values):
            x = np.asarray(values, dtype=float).reshape(-1)
            q1, q3 = np.percentile(x, [25, 75])
            return float(x[(x >= q1) & (x <= q3)].mean())
        st.iqm = wrong_iqm
        st._iqm_b = lambda s: np.array([wrong_iqm(r) for r in s])
    elif name == "median":
        st._median_b = lambda s: np.median(s.reshape(s.shape[0], -1), axis=1)
    elif name == "optimality_gap":
        st._optimality_gap_b = lambda s, gamma=1.0: gamma - s.reshape(s.shape[0], -1).mean(axis=1)
    elif name == "poi_ties":
        st._poi_b = lambda x, y: (x[:, :, None, :] > y[:, None, :, :]).mean(axis=(1, 2)).mean(axis=1)
    elif name == "profile":
        st._score_distribution_b = lambda s, taus: (s.reshape(s.shape[0], -1)[:, :, None] >= taus[None, None, :]).mean(axis=1)
    elif name == "unstratified":
        def pooled(scores, reps, rng):
            x = st._matrix(scores)
            flat = x.reshape(-1)
            return flat[rng.integers(0, flat.size, size=(int(reps), *x.shape))]
        st.stratified_bootstrap = pooled
    elif name == "exact_pooled":
        within = st.stratified_rank_test
        st.stratified_rank_test = lambda groups: within([(np.concatenate([g[0] for g in groups]), np.concatenate([g[1] for g in groups]))])
    elif name == "exact_ties":  # the null distribution is exact_tests.py's, where rank_test and stratified_rank_test look it up
        exact = sys.modules[f"{PACKAGE}.exact_tests"]
        exact._stratum_null = lambda x, y: exact._null_twice_u(x.size, (1,) * (x.size + y.size))
    else:
        raise ValueError(name)


# --- data ---------------------------------------------------------------------------------------------------------------------

def synthetic() -> dict[str, dict[str, np.ndarray]]:
    """Two fixed data sets: 3 tasks of different levels (some scores above 1, rounded algorithms that tie with each other),
    and 2 tasks (even number of tasks for the median) with an algorithm that equals another one run for run on one task."""
    rng = np.random.default_rng(20210827)
    level3 = np.array([0.25, 0.6, 1.05])
    d3 = {
        "A": rng.normal(level3, 0.15, (5, 3)),
        "B": np.round(rng.normal(level3 + 0.1, 0.2, (7, 3)), 1),
        "C": np.round(rng.normal(level3 + 0.15, 0.2, (10, 3)), 1),
        "D": rng.normal(level3 - 0.05, 0.3, (6, 3)),
    }
    level2 = np.array([0.4, 0.9])
    e = rng.normal(level2, 0.2, (8, 2))
    f = rng.normal(level2 + 0.05, 0.2, (8, 2))
    f[:, 0] = e[:, 0]
    d2 = {"E": e, "F": f, "G": np.round(rng.normal(level2, 0.25, (9, 2)), 1)}
    return {"synthetic-3-tasks": d3, "synthetic-2-tasks": d2}


def load_csv(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """{dataset name: {algorithm: [runs, tasks]}}: one dataset per task, with every algorithm that ran it, and, when there
    are several tasks, one over all of them with the algorithms that ran every task with one number of runs (a report's
    scores, `fig2_scores.csv`, can have variants run on one env only)."""
    rows: dict[str, dict[str, dict[str, float]]] = {}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = {"algorithm", "task", "run", "score"} - set(reader.fieldnames or [])
        if missing:
            raise ValueError(f"{path}: missing column(s) {sorted(missing)}")
        for r in reader:
            runs = rows.setdefault(r["algorithm"], {}).setdefault(r["task"], {})
            if r["run"] in runs:
                raise ValueError(f"{path}: duplicate row for {r['algorithm']}, {r['task']}, run {r['run']}")
            runs[r["run"]] = float(r["score"])
    if not rows:
        raise ValueError(f"{path}: no rows")
    tasks = sorted({t for a in rows.values() for t in a})
    key = lambda run: (0, int(run), run) if run.lstrip("-").isdigit() else (1, 0, run)

    def matrix(per_task: dict[str, dict[str, float]], tasks: list[str]) -> np.ndarray:
        return np.array([[per_task[t][run] for run in sorted(per_task[t], key=key)] for t in tasks]).T

    sets = {}
    if len(tasks) > 1:
        every = {a: pt for a, pt in rows.items() if set(pt) == set(tasks) and len({len(pt[t]) for t in tasks}) == 1}
        if every:
            sets[f"{path} (all tasks)"] = {a: matrix(pt, tasks) for a, pt in every.items()}
    for task in tasks:
        sets[f"{path} ({task})"] = {a: matrix(pt, [task]) for a, pt in rows.items() if task in pt}
    return sets


# --- comparison ---------------------------------------------------------------------------------------------------------------

class Report:
    def __init__(self):
        self.failures = 0
        self.lines: list[str] = []

    def point(self, what: str, ours: float, ref: float, quiet_if_ok: bool = False, ref_name: str = "rliable") -> None:
        diff = abs(ours - ref)
        ok = diff <= REL_TOL * max(abs(ours), abs(ref)) or diff <= ABS_FLOOR
        self.failures += not ok
        if not (ok and quiet_if_ok):
            self.lines.append(f"  {what:<34} ours {ours:>+.12f}  {ref_name} {ref:>+.12f}  |diff| {diff:.1e}  {'ok' if ok else 'FAIL'}")

    def interval(self, what: str, ours: tuple[float, float], ref: tuple[float, float], boot: np.ndarray, scale: float,
                 quiet_if_ok: bool = False) -> tuple[bool, list[str]]:
        """ours/ref: (low, high); boot: our bootstrap values of this quantity; scale: its data range."""
        alpha = (1 - LEVEL) / 2
        verdicts = []
        for o, r, a in zip(ours, ref, (alpha, 1 - alpha)):
            if abs(o - r) <= CI_RANGE_FRAC * scale:
                verdicts.append("a")
            else:
                band = np.percentile(boot, [100 * (a - CI_LEVEL_TOL), 100 * (a + CI_LEVEL_TOL)])
                verdicts.append("b" if band[0] - ABS_FLOOR <= r <= band[1] + ABS_FLOOR else "FAIL")
        ok = "FAIL" not in verdicts
        self.failures += not ok
        dev = max(abs(ours[0] - ref[0]), abs(ours[1] - ref[1])) / scale
        if not (ok and quiet_if_ok):
            self.lines.append(f"  {what:<34} ours [{ours[0]:+.4f}, {ours[1]:+.4f}]  rliable [{ref[0]:+.4f}, {ref[1]:+.4f}]  "
                              f"max dev {dev:6.2%} of range {scale:.3g}  {'ok' if ok else 'FAIL'} ({'/'.join(verdicts)})")
        return ok, verdicts


def check_dataset(name: str, data: dict[str, np.ndarray], st, reps: int, seed: int, rep: Report) -> None:
    from rliable import library as rly
    from rliable import metrics as rlm

    rep.lines.append(f"\n=== {name}: " + ", ".join(f"{k} {v.shape[0]} runs x {v.shape[1]} tasks" for k, v in data.items()))
    rep.lines.append(" point estimates (tolerance: relative 1e-9, absolute floor 1e-12)")
    ours = st.aggregate_metrics(data, reps=reps, seed=seed)
    rl_funcs = {"iqm": rlm.aggregate_iqm, "mean": rlm.aggregate_mean, "median": rlm.aggregate_median,
                "optimality_gap": rlm.aggregate_optimality_gap}
    our_funcs = {"iqm": st.aggregate_iqm, "mean": st.aggregate_mean, "median": st.aggregate_median,
                 "optimality_gap": st.aggregate_optimality_gap}
    for algo, x in data.items():
        for m in st.METRICS:
            rep.point(f"{m}({algo})", ours[algo][m].point, float(rl_funcs[m](x)))
            rep.point(f"{m}({algo}) [aggregate_{m}]", our_funcs[m](x), float(rl_funcs[m](x)), quiet_if_ok=True)
    keys = list(data)
    for a in keys:
        for b in keys:
            if a != b:
                rep.point(f"P({a} > {b})", st.probability_of_improvement(data[a], data[b]),
                          float(rlm.probability_of_improvement(data[a], data[b])))
    rep.lines.append(" exact rank tests, two-sided (rliable has no counterpart; U against rliable's P(X > Y) x m n tasks, p against "
                     f"scipy's exact Mann-Whitney or {PERM_SAMPLES} relabellings within each task, pass within {PERM_SE:g} s.e.)")
    for a, b in zip(keys, keys[1:]):
        check_exact(rep, a, b, data[a], data[b], st, seed, rlm)
    allv = np.concatenate([v.reshape(-1) for v in data.values()])
    taus = np.unique(np.concatenate([np.linspace(allv.min() - 0.1, allv.max() + 0.1, 101), allv]))
    worst = {"run": 0.0, "avg": 0.0}
    for algo, x in data.items():
        for kind, ourf, rlf in (("run", st.score_distribution, rly.score_distributions),
                                ("avg", st.average_score_distribution, rly.average_score_distributions)):
            o, r = ourf(x, taus), np.asarray(rlf(x, taus), dtype=float)
            bad = np.flatnonzero(np.abs(o - r) > np.maximum(REL_TOL * np.maximum(np.abs(o), np.abs(r)), ABS_FLOOR))
            worst[kind] = max(worst[kind], float(np.max(np.abs(o - r))))
            for i in bad:
                rep.point(f"{kind} profile({algo}) tau={taus[i]:.4g}", float(o[i]), float(r[i]))
            if not bad.size:
                rep.lines.append(f"  {kind + ' profile(' + algo + ')':<34} {taus.size} taus, max |diff| {np.max(np.abs(o - r)):.1e}  ok")
    prof = st.performance_profile(data, taus, reps=1, seed=seed)
    for algo in data:  # the profile function's own values, too
        for i in np.flatnonzero(prof[algo].values != st.score_distribution(data[algo], taus)):
            rep.point(f"performance_profile({algo}) tau={taus[i]:.4g}", float(prof[algo].values[i]), float(rly.score_distributions(data[algo], taus)[i]))

    rep.lines.append(f" 95% percentile CIs, reps={reps} each (pass: (a) within {CI_RANGE_FRAC:.0%} of the data range, or (b) rliable's "
                     f"endpoint within our bootstrap quantiles at level +-{CI_LEVEL_TOL})")
    np.random.seed(seed)
    agg = lambda x: np.array([rlm.aggregate_iqm(x), rlm.aggregate_mean(x), rlm.aggregate_median(x), rlm.aggregate_optimality_gap(x)])
    _, rl_ci = rly.get_interval_estimates(data, agg, reps=reps)
    for algo, x in data.items():
        boot = st._bootstrap(lambda s: st._aggregates_b(s, 1.0), [x], reps, st._rng_for(seed, str(algo)))
        scale = float(np.ptp(x)) or 1.0
        for i, m in enumerate(st.METRICS):
            iv = ours[algo][m]
            check_our_interval(rep, f"{m}({algo})", iv, boot[:, i])
            rep.interval(f"{m}({algo})", (iv.low, iv.high), (float(rl_ci[algo][0, i]), float(rl_ci[algo][1, i])), boot[:, i], scale)
    pairs = list(zip(keys, keys[1:]))
    our_poi = st.pairwise_probability_of_improvement(data, pairs, reps=reps, seed=seed)
    np.random.seed(seed)
    _, rl_poi = rly.get_interval_estimates({f"{a}>{b}": (data[a], data[b]) for a, b in pairs}, rlm.probability_of_improvement, reps=reps)
    for a, b in pairs:
        iv = our_poi[(a, b)]
        boot = st._bootstrap(st._poi_b, [data[a], data[b]], reps, st._rng_for(seed, f"{a}\x00{b}"))[:, 0]
        check_our_interval(rep, f"P({a} > {b})", iv, boot)
        r = np.asarray(rl_poi[f"{a}>{b}"]).reshape(-1)
        rep.interval(f"P({a} > {b})", (iv.low, iv.high), (float(r[0]), float(r[1])), boot, 1.0)
    grid = np.linspace(allv.min(), allv.max(), 21)
    our_prof = st.performance_profile(data, grid, reps=reps, seed=seed)
    np.random.seed(seed)
    rl_pts, rl_bands = rly.create_performance_profile(data, grid, reps=reps)
    for algo, x in data.items():
        p = our_prof[algo]
        boot = st._bootstrap(lambda s: st._score_distribution_b(s, grid), [x], reps, st._rng_for(seed, str(algo)))
        for i in range(grid.size):
            rep.point(f"profile({algo}) tau={grid[i]:.3g}", float(p.values[i]), float(rl_pts[algo][i]), quiet_if_ok=True)
        n_fail, worst_dev, rules = 0, 0.0, set()
        for i, tau in enumerate(grid):
            iv = st.Interval(float(p.values[i]), float(p.low[i]), float(p.high[i]))
            check_our_interval(rep, f"profile({algo}) tau={tau:.3g}", iv, boot[:, i])
            ok, verdicts = rep.interval(f"profile({algo}) tau={tau:.3g}", (iv.low, iv.high),
                                        (float(rl_bands[algo][0, i]), float(rl_bands[algo][1, i])), boot[:, i], 1.0, quiet_if_ok=True)
            worst_dev = max(worst_dev, abs(iv.low - rl_bands[algo][0, i]), abs(iv.high - rl_bands[algo][1, i]))
            rules.update(verdicts)
            n_fail += not ok
        rep.lines.append(f"  {'profile band(' + algo + ')':<34} {grid.size} taus, values equal, max endpoint dev {worst_dev:.4f}, "
                         f"rules used {'/'.join(sorted(rules))}, {n_fail} failing  {'ok' if not n_fail else 'FAIL'}")


def check_exact(rep: Report, a: str, b: str, x: np.ndarray, y: np.ndarray, st, seed: int, rlm) -> None:
    """Our exact rank test of a against b: U (or the sum of per-task U) is rliable's P(a > b) times m n tasks; the p-value is
    scipy's exact Mann-Whitney on one task without ties, else the share of random within-task relabellings at least as far
    from m n tasks / 2 as the observed statistic (a Monte-Carlo estimate of the same exact p)."""
    import scipy.stats

    u, p = st.rank_test_tasks(x, y)
    m, n, tasks = x.shape[0], y.shape[0], x.shape[1]
    rep.point(f"U({a} v {b}) [P(X > Y) m n tasks]", u, float(rlm.probability_of_improvement(x, y)) * m * n * tasks)
    ties = any(np.unique(np.concatenate([x[:, t], y[:, t]])).size < m + n for t in range(tasks))
    if tasks == 1 and not ties:
        rep.point(f"exact p({a} v {b})", p, float(scipy.stats.mannwhitneyu(x[:, 0], y[:, 0], alternative="two-sided", method="exact").pvalue),
                  ref_name="scipy exact Mann-Whitney")
        return
    rng = np.random.default_rng([seed, 20])
    total = np.zeros(PERM_SAMPLES)
    for t in range(tasks):  # relabel within task t only
        z = rng.permuted(np.tile(np.concatenate([x[:, t], y[:, t]]), (PERM_SAMPLES, 1)), axis=1)
        xa, ya = z[:, :m, None], z[:, None, m:]
        total += (xa > ya).sum(axis=(1, 2)) + 0.5 * (xa == ya).sum(axis=(1, 2))
    centre = m * n * tasks / 2
    p_mc = float(np.mean(np.abs(total - centre) >= abs(u - centre) - 1e-9))
    se = float(np.sqrt(max(p, 1 / PERM_SAMPLES) * (1 - p) / PERM_SAMPLES))
    ok = abs(p - p_mc) <= PERM_SE * se
    rep.failures += not ok
    kind = ", ".join(k for k, on in (("stratified", tasks > 1), ("ties", ties)) if on)
    rep.lines.append(f"  {'exact p(' + a + ' v ' + b + ')':<34} ours {p:.6f} ({kind})  {PERM_SAMPLES} relabellings {p_mc:.6f}  "
                     f"|diff| {abs(p - p_mc) / se:.1f} s.e.  {'ok' if ok else 'FAIL'}")


def check_our_interval(rep: Report, what: str, iv, boot: np.ndarray) -> None:
    """Our interval is the percentile interval of exactly the bootstrap values the script recomputed (same seed, same draws)."""
    lo, hi = np.percentile(boot, [2.5, 97.5])
    if not (np.isclose(lo, iv.low, rtol=0, atol=1e-12) and np.isclose(hi, iv.high, rtol=0, atol=1e-12)):
        rep.failures += 1
        rep.lines.append(f"  {what:<34} our interval [{iv.low}, {iv.high}] is not the percentiles [{lo}, {hi}] of its samples  FAIL")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("csv", nargs="*", type=Path, help="CSV files with columns algorithm,task,run,score")
    ap.add_argument("--reps", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-synthetic", action="store_true")
    ap.add_argument("--perturb", choices=PERTURBATIONS, help="swap in a wrong definition: the check must fail")
    args = ap.parse_args(argv)

    import arch
    import rliable
    import scipy

    st = load_stats()
    if args.perturb:
        perturb(st, args.perturb)
    print(f"stats.py: {STATS_PATH}\nrliable {getattr(rliable, '__version__', '1.2.0 (no __version__)')}, arch {arch.__version__}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}; perturbation: {args.perturb or 'none'}")
    try:
        sets = {} if args.no_synthetic else synthetic()
        for p in args.csv:
            sets.update(load_csv(p))
    except (OSError, ValueError) as e:
        print(f"bad input: {e}", file=sys.stderr)
        return 2
    if not sets:
        print("no data: give CSV files or leave out --no-synthetic", file=sys.stderr)
        return 2
    rep = Report()
    for name, data in sets.items():
        check_dataset(name, data, st, args.reps, args.seed, rep)
    print("\n".join(rep.lines))
    print(f"\n{'FAILED' if rep.failures else 'PASSED'}: {rep.failures} comparison(s) beyond tolerance")
    return 1 if rep.failures else 0


if __name__ == "__main__":
    sys.exit(main())
