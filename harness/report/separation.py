"""When do two learning curves separate? Per evaluation step, for one claimed pair (X, Y) on one env.

At every evaluation step s, each run contributes its evaluation return at s (the mean of its seeded greedy episodes). Over
the runs of each variant, per step:

- the IQM of the returns with a 95% bootstrap CI (rliable's sample-efficiency curve; on one env the stratified bootstrap is
  the plain one, and the IQM of raw returns orders variants as the IQM of normalised scores does: normalisation is affine);
- P(X > Y), the probability that a run of X scores higher than a run of Y at s (ties count 1/2), with its 95% bootstrap CI,
  the effect size;
- the exact two-sided Mann-Whitney p-value of X's returns against Y's at s (`stats.rank_test`), the test.

"Separated from step S on": the first step S such that at S and at every later evaluation the exact test gives p <= 0.05 in
the same direction. These per-step tests are NOT corrected for the number of steps (21 at the long budget): a single step with
p <= 0.05 is weak evidence; a run of them to the end of training is the pattern to read. The verdict on a claim is the claims
check on the final scores, not this curve.

Everything here is a pure function of a curves table (columns env, variant, seed, step, mean_return) and imports neither torch
nor gymnasium.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import stats

ALPHA = 0.05
REPS = 2000


def per_step(curves: pd.DataFrame, x: str, y: str, env: str, reps: int = REPS) -> pd.DataFrame:
    """One row per evaluation step that both variants have on `env`, with the seeds each has there."""
    sub = curves[curves.env == env]
    wide = {v: sub[sub.variant == v].pivot_table(index="step", columns="seed", values="mean_return") for v in (x, y)}
    steps = sorted(set(wide[x].index) & set(wide[y].index))
    rows = []
    for s in steps:
        a, b = (wide[v].loc[s].dropna().to_numpy(dtype=float) for v in (x, y))
        if len(a) < 2 or len(b) < 2:
            continue
        iq = stats.aggregate_metrics({x: a[:, None], y: b[:, None]}, reps=reps, seed=0)
        poi = stats.probability_of_improvement_ci(a[:, None], b[:, None], reps=reps, seed=0)
        _, p = stats.rank_test(a, b)
        rows.append({"step": int(s), "n_x": len(a), "n_y": len(b),
                     "iqm_x": iq[x]["iqm"].point, "iqm_x_low": iq[x]["iqm"].low, "iqm_x_high": iq[x]["iqm"].high,
                     "iqm_y": iq[y]["iqm"].point, "iqm_y_low": iq[y]["iqm"].low, "iqm_y_high": iq[y]["iqm"].high,
                     "poi": poi.point, "poi_low": poi.low, "poi_high": poi.high, "p": float(p)})
    return pd.DataFrame(rows, columns=["step", "n_x", "n_y", "iqm_x", "iqm_x_low", "iqm_x_high", "iqm_y", "iqm_y_low",
                                       "iqm_y_high", "poi", "poi_low", "poi_high", "p"])


def separated_from(table: pd.DataFrame, alpha: float = ALPHA) -> tuple[int | None, str | None]:
    """(S, direction): the first step from which every evaluation to the last has p <= alpha with the same sign of
    P(X > Y) - 0.5 ("X higher" or "Y higher"); (None, None) when the last step itself is not such a step."""
    if table.empty:
        return None, None
    sig = (table.p <= alpha).to_numpy()
    sign = np.sign(table.poi.to_numpy() - 0.5)
    if not sig[-1] or sign[-1] == 0:
        return None, None
    k = len(table) - 1
    while k > 0 and sig[k - 1] and sign[k - 1] == sign[-1]:
        k -= 1
    return int(table.step.iloc[k]), ("X higher" if sign[-1] > 0 else "Y higher")


def significant_steps(table: pd.DataFrame, alpha: float = ALPHA) -> list[tuple[int, str, float]]:
    """(step, "X higher" or "Y higher", p) for every step whose exact test gives p <= alpha, in step order."""
    return [(int(r.step), "X higher" if r.poi > 0.5 else "Y higher", float(r.p)) for r in table.itertuples() if r.p <= alpha]


def _steps_text(hits: list[tuple[int, str, float]], x: str, y: str, total: int) -> str:
    """'p <= 0.05 at step 60,000 (TD3 higher, p = 0.0079) and 90,000 (...), uncorrected over 21 steps'."""
    if not hits:
        return f"no step with p <= {ALPHA:g}"
    each = [f"{s:,} ({x if d == 'X higher' else y} higher, p = {p:.2g})" for s, d, p in hits]
    listed = each[0] if len(each) == 1 else ", ".join(each[:-1]) + " and " + each[-1]
    return f"p <= {ALPHA:g} at step{'s' * (len(hits) > 1)} {listed}, uncorrected over {total} steps"


def figure(table: pd.DataFrame, x: str, y: str, env: str, alpha: float = ALPHA):
    """Top: the IQM of each variant's return per step with its 95% CI band. Bottom: P(X > Y) per step with its CI band, the
    0.5 line, and a filled marker at the steps where the exact test gives p <= alpha."""
    from .figures import pyplot

    plt = pyplot()

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for name, key, color in ((x, "x", "C0"), (y, "y", "C1")):
        n = int(table[f"n_{key}"].max()) if len(table) else 0
        top.plot(table.step, table[f"iqm_{key}"], color=color, label=f"{name} (n={n})")
        top.fill_between(table.step, table[f"iqm_{key}_low"], table[f"iqm_{key}_high"], color=color, alpha=0.2, linewidth=0)
    top.set_ylabel("evaluation return: IQM, 95% CI")
    top.set_title(f"{env}: {x} against {y}")
    top.grid(alpha=0.3)
    top.legend(fontsize=8, loc="best")
    bottom.plot(table.step, table.poi, color="k")
    bottom.fill_between(table.step, table.poi_low, table.poi_high, color="k", alpha=0.15, linewidth=0)
    bottom.axhline(0.5, color="grey", linestyle="--", linewidth=1)
    sig = table[table.p <= alpha]
    bottom.scatter(sig.step, sig.poi, color="C3", zorder=3, s=18, label=f"exact test p <= {alpha:g} (uncorrected over steps)")
    bottom.set_ylim(-0.02, 1.02)
    bottom.set_ylabel(f"P({x} > {y})")
    bottom.set_xlabel("environment steps")
    bottom.grid(alpha=0.3)
    if len(sig):
        bottom.legend(fontsize=8, loc="best")
    return fig


def _pair_lines(curves: pd.DataFrame, title: str, x: str, y: str, env: str, stem: str, files: dict) -> list[str]:
    """One pair on one env: its line and its figure (added to `files` under its path)."""
    table = per_step(curves, x, y, env)
    if table.empty:
        return [f"- {title} on {env}: fewer than 2 finished runs of each"]
    slug = "".join(c if c.isalnum() else "_" for c in f"{x}_v_{y}").strip("_").lower()
    path = f"figures/{stem}_separation_{env}_{slug}.png"
    files[path] = figure(table, x, y, env)
    start, direction = separated_from(table)
    last = table.iloc[-1]
    when = (f"separated from step {start:,} on ({x if direction == 'X higher' else y} higher)" if start is not None
            else f"not separated at the last evaluation ({_steps_text(significant_steps(table), x, y, len(table))})")
    return [f"- {title} on {env}: **{when}**. At the last evaluation (step {int(last.step):,}, {int(last.n_x)} v "
            f"{int(last.n_y)} runs): IQM {last.iqm_x:.0f} [{last.iqm_x_low:.0f}, {last.iqm_x_high:.0f}] against "
            f"{last.iqm_y:.0f} [{last.iqm_y_low:.0f}, {last.iqm_y_high:.0f}], P({x} > {y}) = {last.poi:.2f} "
            f"[{last.poi_low:.2f}, {last.poi_high:.2f}], exact p = {last.p:.3f}", "",
            f"![{title} on {env}]({path})", ""]


def section(curves: pd.DataFrame, pairs: list[tuple[str, str, str]], envs: list[str], stem: str) -> tuple[list[str], dict]:
    """The report's "When do the curves separate?" section and its figures ({path under the output folder: figure}): one
    figure and one line per (title, X, Y) pair and env that both variants ran on; pairs whose variants are missing are
    named as not run."""
    lines = ["## When do the curves separate?", "",
             "Per evaluation step, over the runs of each variant: the IQM of the return with a 95% bootstrap CI (top), and "
             "P(X > Y) with its 95% bootstrap CI (bottom), the effect size; a red dot where the exact two-sided Mann-Whitney test "
             f"at that step gives p <= {ALPHA:g}. The per-step tests are not corrected for the number of steps: read a run of "
             "dots to the end of training, not a single one. \"Separated from step S on\": p <= 0.05, in the same direction, "
             "at S and at every later evaluation. The claims check (final scores) is the verdict; this says when.", ""]
    files: dict = {}
    present = set(curves.variant) if len(curves) else set()
    for title, x, y in pairs:
        if x not in present or y not in present:
            lines.append(f"- {title}: not run (or not finished) for both at this budget")
            continue
        for env in envs:
            lines += _pair_lines(curves, title, x, y, env, stem, files)
    return (lines if lines[-1] == "" else [*lines, ""]), files  # a blank line ends the list: what follows is not part of its last item
