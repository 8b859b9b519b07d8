"""`<out>/explore.md`: deep exploration on MountainCarContinuous (issue 13), recomputed from run directories only.

What each trial's run directory gives (harness/train.py):
  evaluations.csv  success_rate: the fraction of an evaluation's greedy episodes that terminated (reached the flag)
                   before the 999-step limit (envs whose config says env.success: terminated)
  meta.json        first_success_step: the env step at which the first *training* episode reached the flag; null when
                   none did, i.e. censored at the run's total_steps (never a number for such a seed)
  visits.npz       a 2D histogram of the replay buffer's observations (position, velocity) on fixed bins
  metrics.csv      head_spread (Multi-TD3): mean pairwise L2 distance between the heads' actions on the minibatch

Definitions used below:
  - a seed *reaches the goal* (final policy) when at least SOLVED_FRACTION of its last evaluation's episodes do;
  - a seed *reaches the goal in training* when first_success_step is not null;
  - the Wilson score interval (`stats.wilson_interval`) for a proportion k/n;
  - a claim "A reaches the goal in more seeds than B" is *supported* when the one-sided Fisher exact test of A's
    against B's seed counts gives p < ALPHA, *contradicted* when the reverse one-sided test does, else *undecided*;
  - a seed whose meta.json has no first_success_step key (a run from before the field) is left out of the training
    counts, not counted as censored.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from algorithms.notes import RECONSTRUCTION_NOTE

from ..runner import TrialSpec, load_experiment
from . import failures_section, load_trials, provenance_block
from .stats import ALPHA, bootstrap_ci, fisher_verdict, kaplan_meier, km_median, smallest_decisive_count, wilson_interval
from .text import fmt, write

SOLVED_FRACTION = 0.5
VARIABLE_NAMES = {"MountainCarContinuous": ("position", "velocity")}
# The outside reference: RL Zoo's (rl-baselines3-zoo, benchmark.md) published returns on MountainCarContinuous-v0, one
# run each, after 300k steps with hyperparameters tuned for this task (Ornstein-Uhlenbeck action noise, sigma 0.5).
RL_ZOO_REFERENCE = {"env_id": "MountainCarContinuous-v0", "steps": 300_000, "noise": "Ornstein-Uhlenbeck action noise, sigma 0.5",
                    "returns": {"TD3": 93.483, "DDPG": 93.512}}


# --- reading the runs ---------------------------------------------------------------------------------
def load_explore(specs: list[TrialSpec]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(curves, trials): `report.load_trials` plus, per trial, the final success rate, its episodes, first_success_step,
    from the run's record (read once by `load_trials`)."""
    curves, trials = load_trials(specs)
    extra = []
    for s, row in zip(specs, trials.itertuples()):
        rec = {"final_success": np.nan, "eval_episodes": int(s.config["eval_episodes"]), "total_steps": int(s.config["total_steps"]),
               "first_success_step": np.nan, "reached_in_training": False, "training_known": False, "train_successes": np.nan}
        if row.status == "finished":
            ev, meta = row.record.evaluations, row.record.meta
            if "success_rate" in ev and len(ev):
                rec["final_success"] = float(ev["success_rate"].iloc[-1])
            first = meta.get("first_success_step")
            rec["training_known"] = "first_success_step" in meta  # absent (a run from before the field): unknown, not censored
            rec["reached_in_training"] = first is not None
            rec["first_success_step"] = float(first) if first is not None else np.nan
            rec["train_successes"] = meta.get("train_successes", np.nan)
        extra.append(rec)
    return curves, pd.concat([trials, pd.DataFrame(extra, index=trials.index)], axis=1)


def summarise_success(trials: pd.DataFrame, variants: list[str]) -> pd.DataFrame:
    """Per variant: seeds finished, seeds whose final policy reaches the goal, pooled final-episode successes (Wilson CIs),
    seeds that reached the goal in training, median first success among them, KM median, censoring step."""
    rows = []
    for variant in variants:
        g = trials[(trials.variant == variant) & (trials.status == "finished")]
        has = g.final_success.notna()
        n, fs = int(has.sum()), g.final_success[has]
        solved = int((fs >= SOLVED_FRACTION).sum())
        episodes = int(g.eval_episodes[has].sum())
        successes = int(np.rint(fs * g.eval_episodes[has]).sum())
        known = g[g.training_known]
        reached = known[known.reached_in_training]
        times = [float(t) if r else float(T) for t, r, T in zip(known.first_success_step, known.reached_in_training, known.total_steps)]
        rows.append({
            "variant": variant, "finished": len(g), "known": len(known), "n": n, "solved": solved, "solved_ci": wilson_interval(solved, n),
            "successes": successes, "episodes": episodes, "success_ci": wilson_interval(successes, episodes),
            "mean_final_success": float(fs.mean()) if n else np.nan,
            "reached": len(reached), "median_first": float(reached.first_success_step.median()) if len(reached) else None,
            "km_median": km_median(times, list(known.reached_in_training)) if len(known) else None,
            "censored": len(known) - len(reached), "censored_at": sorted({int(t) for t in known.total_steps[~known.reached_in_training]}),
            "first_steps": sorted(int(t) for t in reached.first_success_step)})
    return pd.DataFrame(rows)


def load_visits(trials: pd.DataFrame, variants: list[str]) -> dict[str, dict]:
    """Per variant: the visits.npz counts summed over its finished seeds (same bins), with the edges and the seed count."""
    out = {}
    for variant in variants:
        total, edges, n = None, None, 0
        for r in trials[(trials.variant == variant) & (trials.status == "finished")].itertuples():
            z = r.record.visits
            if z is None:
                continue
            counts, these = z["counts"], (z["x_edges"], z["y_edges"])
            if edges is not None and not all(np.array_equal(a, b) for a, b in zip(edges, these)):
                raise ValueError(f"{Path(r.run_dir) / 'visits.npz'}: other bins than the variant's other seeds")
            total, edges, n = (counts if total is None else total + counts), these, n + 1
        if total is not None:
            out[variant] = {"counts": total, "x_edges": edges[0], "y_edges": edges[1], "seeds": n}
    return out


def load_head_spread(trials: pd.DataFrame) -> pd.DataFrame:
    """Rows (variant, seed, step, head_spread) from the metrics.csv of every finished trial that logs it."""
    frames = []
    for r in trials[trials.status == "finished"].itertuples():
        m = r.record.metrics
        if m is not None and "head_spread" in m:
            m = m[["step", "head_spread"]].dropna()
            frames.append(m.assign(variant=r.variant, seed=r.seed))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["step", "head_spread", "variant", "seed"])


def exploration_per_run(trials: pd.DataFrame, spread: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per finished trial with a visits.npz: `coverage`, the fraction of the histogram's bins its replay buffer
    visited; `farthest`, the upper edge of the rightmost visited position bin (dimension 0); `head_spread`, the mean of
    its logged head_spread (NaN where the algorithm logs none). `spread`: `load_head_spread(trials)`, if already read."""
    spread = (load_head_spread(trials) if spread is None else spread).groupby(["variant", "seed"]).head_spread.mean()
    rows = []
    for r in trials[trials.status == "finished"].itertuples():
        z = r.record.visits
        if z is None:
            continue
        counts, x_edges = z["counts"], z["x_edges"]
        cols = np.nonzero(counts.sum(1))[0]  # counts[position bin, velocity bin]
        rows.append({"env": r.env, "variant": r.variant, "seed": r.seed, "coverage": float((counts > 0).mean()),
                     "farthest": float(x_edges[cols.max() + 1]) if len(cols) else float("nan"),
                     "head_spread": float(spread.get((r.variant, r.seed), float("nan")))})
    return pd.DataFrame(rows, columns=["env", "variant", "seed", "coverage", "farthest", "head_spread"])


def exploration_numbers(trials: pd.DataFrame, variants: list[str], claims, goal: float | None, spread: pd.DataFrame | None = None) -> list[str]:
    """The heatmaps and the head-spread plot in numbers: per variant the bins visited, the farthest position reached and
    the mean head spread (mean over seeds, 95% bootstrap CI), and P(A > B) on them for each claim's pair."""
    from . import evidence

    runs = exploration_per_run(trials, spread)
    if runs.empty:
        return []

    def mean_ci(v: np.ndarray, fmt: str) -> str:
        if not len(v):
            return "n/a"
        lo, hi = bootstrap_ci(v)
        return format(v.mean(), fmt) + (f" [{format(lo, fmt)}, {format(hi, fmt)}]" if np.isfinite(lo) else "")

    lines = ["## Exploration in numbers", "",
             "Per run, from its replay buffer at the end of training (warm-up included): the share of the 2D histogram's bins it "
             "visited, and the farthest position it reached (the upper edge of its rightmost visited bin"
             + (f"; the goal is at {goal:g}" if goal is not None else "") + "); for Multi-TD3, its mean head spread over training. "
             "Mean over runs with a 95% bootstrap CI.", "",
             "| variant | runs | bins visited | farthest position, mean [95% CI] | farthest position, best run | mean head spread |",
             "|---|---|---|---|---|---|"]
    for variant in variants:
        g = runs[runs.variant == variant]
        if g.empty:
            continue
        hs = g.head_spread.dropna().to_numpy()
        lines.append(f"| {variant} | {len(g)} | {mean_ci(100 * g.coverage.to_numpy(), '.1f')}% | {mean_ci(g.farthest.to_numpy(), '.3f')} "
                     f"| {g.farthest.max():.3f} | {mean_ci(hs, '.4f') if len(hs) else 'n/a'} |")
    lines.append("")
    for c in claims:
        for key, what in (("coverage", "bins visited"), ("farthest", "farthest position"), ("head_spread", "head spread")):
            sub = runs.dropna(subset=[key])
            if not (sub.variant == c.a).any() or not (sub.variant == c.b).any():
                continue
            x = evidence.claim_exact(sub.assign(norm=sub[key]), c.a, c.b, [sub.env.iloc[0]])
            lines.append(f"- {what}: {_exact_cell(x, c.a, c.b)}")
    return [*lines, ""]


# --- figures ------------------------------------------------------------------------------------------
def _plt():
    from .figures import plt  # the reports' pyplot, on the Agg backend

    return plt


def _save(fig, path: Path) -> Path:
    from .figures import save  # imported when a figure is saved, so the module loads without matplotlib

    return save(fig, path)


def env_facts(exp, env_id: str) -> dict:
    """What the report says of the env, from the experiment's `env_facts` table (harness/conf/experiment/explore.yaml):
    its episodes' time limit (`max_episode_steps`), the return gymnasium calls solved (`reward_threshold`) and the goal
    position drawn on the heatmaps (`goal_position`). A table, not gymnasium's registry, so that rendering a report imports
    no gymnasium; tests/test_explore.py checks it against the registry. {} for an env the table does not list."""
    return dict((exp.get("env_facts") or {}).get(env_id) or {})


def _episode_steps(facts: dict) -> str:
    """The env's time limit from `env_facts` ("?" where the table does not give one)."""
    steps = facts.get("max_episode_steps")
    return "?" if steps is None else f"{int(steps):,}"


def _goal(facts: dict) -> float | None:
    goal = facts.get("goal_position")
    return None if goal is None else float(goal)


def heatmaps(visits: dict[str, dict], variants: list[str], env_id: str, path: Path, goal: float | None = None) -> Path:
    """One panel per variant of its summed visits; `goal`: a position to mark (dashed), if the env has one."""
    from matplotlib.colors import LogNorm

    plt = _plt()
    shown = [v for v in variants if v in visits]
    fig, axes = plt.subplots(1, max(1, len(shown)), figsize=(3.3 * max(1, len(shown)), 3.2), squeeze=False, sharey=True)
    xname, yname = next((v for k, v in VARIABLE_NAMES.items() if env_id.startswith(k)), ("obs[0]", "obs[1]"))
    vmax = max([int(visits[v]["counts"].max()) for v in shown] + [1])
    image = None
    for ax, variant in zip(axes[0], shown):
        v = visits[variant]
        counts = np.ma.masked_equal(v["counts"].T.astype(float), 0)  # rows: dim 1 (velocity); unvisited bins blank
        image = ax.imshow(counts, origin="lower", aspect="auto", norm=LogNorm(vmin=1, vmax=max(vmax, 2)), cmap="viridis",
                          extent=[v["x_edges"][0], v["x_edges"][-1], v["y_edges"][0], v["y_edges"][-1]])
        if goal is not None:
            ax.axvline(goal, color="red", linestyle="--", linewidth=0.8)
        ax.set_title(f"{variant}\n({v['seeds']} seed(s), {int(v['counts'].sum()):,} transitions)", fontsize=7)
        ax.set_xlabel(xname)
    axes[0][0].set_ylabel(yname)
    if image is not None:
        fig.colorbar(image, ax=list(axes[0]), shrink=0.8, label="transitions in the replay buffer (log scale)")
    fig.suptitle("Where the training data lies (replay buffer, summed over seeds; dashed: the goal)", fontsize=9, y=1.08)
    return _save(fig, path)


def first_success_plot(trials: pd.DataFrame, variants: list[str], path: Path) -> Path:
    """Per variant: the fraction of seeds that have reached the goal in training by each step (1 - Kaplan-Meier), with
    the censored seeds marked at the step where their runs ended."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for i, variant in enumerate(variants):
        g = trials[(trials.variant == variant) & (trials.status == "finished") & trials.training_known]
        if g.empty:
            continue
        times = [float(t) if r else float(T) for t, r, T in zip(g.first_success_step, g.reached_in_training, g.total_steps)]
        steps, reached = kaplan_meier(times, list(g.reached_in_training))
        end = float(g.total_steps.max())
        xs = np.concatenate([[0.0], steps, [end]])
        ys = np.concatenate([[0.0], reached, [reached[-1] if len(reached) else 0.0]])
        ax.step(xs, ys, where="post", color=f"C{i}", label=f"{variant} ({int(g.reached_in_training.sum())} of {len(g)})")
        censored = g[~g.reached_in_training]
        if len(censored):
            ax.plot(censored.total_steps.astype(float), [ys[-1]] * len(censored), "|", color=f"C{i}", markersize=12, markeredgewidth=1.5)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("fraction of seeds that reached the goal in training")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("First success in training (1 - Kaplan-Meier; |: seeds censored at the end of their run)", fontsize=9)
    return _save(fig, path)


def head_spread_plot(spread: pd.DataFrame, variants: list[str], path: Path) -> Path:
    """Per variant that logs it: head_spread over training, mean over seeds with a 95% bootstrap CI band (colours as in the
    other figures: the variant's place in `variants`)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for variant, g in spread.groupby("variant", sort=False):
        i = variants.index(variant) if variant in variants else len(variants)
        wide = g.pivot_table(index="step", columns="seed", values="head_spread")
        mean = wide.mean(1)
        ci = np.array([bootstrap_ci(row.dropna().to_numpy()) for _, row in wide.iterrows()])
        ax.plot(mean.index, mean.values, color=f"C{i}", label=f"{variant} (n={wide.shape[1]})")
        if np.isfinite(ci).any():
            ax.fill_between(mean.index, ci[:, 0], ci[:, 1], color=f"C{i}", alpha=0.2, linewidth=0)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean pairwise L2 distance of the heads' actions")
    ax.grid(alpha=0.3)
    if len(spread):
        ax.legend(fontsize=7)
    ax.set_title("Head spread on the training minibatch (mean over seeds, 95% bootstrap CI)", fontsize=9)
    return _save(fig, path)


# --- the report ---------------------------------------------------------------------------------------
_fmt, _write = fmt, write  # harness/report/text.py


def _pct(x: float) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:.0f}%"


def _ci(ci: tuple[float, float]) -> str:
    return "n/a" if not np.isfinite(ci[0]) else f"[{_pct(ci[0])}, {_pct(ci[1])}]"


def _steps(x) -> str:
    return f"{int(x):,}"


def _missing(x) -> bool:
    """None or NaN (pandas turns a None in a numeric column into NaN)."""
    return x is None or (isinstance(x, float) and math.isnan(x))


def claim_line(text: str, a: str, b: str, summary: pd.DataFrame, measure: str, budget: str) -> str:
    """One verdict line: "supported / contradicted / undecided at this budget", with the counts and p-values it rests on.
    `measure`: "solved" (final policy) or "reached" (training), counted over the variants' finished seeds."""
    return claim_test(text, a, b, summary, measure)[0]


def claim_test(text: str, a: str, b: str, summary: pd.DataFrame, measure: str) -> tuple[str, float | None]:
    """(`claim_line`'s line, the one-sided Fisher p in the claimed direction, None when there is nothing to test)."""
    ra, rb = summary[summary.variant == a], summary[summary.variant == b]
    what = {"solved": f"final policy reaches the goal (>= {SOLVED_FRACTION:.0%} of the last evaluation's episodes)",
            "reached": "reached the goal at least once in training"}[measure]
    if ra.empty or rb.empty:
        return f"- **{text}** ({what}): **undecided at this budget**: {a if ra.empty else b} has no trials here.", None
    ra, rb = ra.iloc[0], rb.iloc[0]
    n_a, n_b = (int(r.n) if measure == "solved" else int(r.known) for r in (ra, rb))
    k_a, k_b = int(ra[measure]), int(rb[measure])
    verdict, p_more, p_less = fisher_verdict(k_a, n_a, k_b, n_b)
    nums = (f"{a}: {k_a} of {n_a} seeds, {b}: {k_b} of {n_b}; one-sided Fisher exact p = {_fmt(p_more, 3)} ({a} more often), "
            f"p = {_fmt(p_less, 3)} ({b} more often); p < {ALPHA} decides")
    if n_a == 0 or n_b == 0:
        nums = f"{a}: {k_a} of {n_a} seeds, {b}: {k_b} of {n_b}: no finished seeds to compare"
    elif k_a == 0 and k_b == 0:
        k_min = smallest_decisive_count(n_a, n_b)
        nums += (f". No seed of either variant reached the goal, so the test has nothing to compare; with these seeds, {a} would "
                 + (f"need at least {k_min} of {n_a} against {b}'s 0 for p < {ALPHA}" if k_min else f"not reach p < {ALPHA} even at {n_a} of {n_a}"))
    return f"- **{text}** ({what}): **{verdict} at this budget**. {nums}.", (p_more if n_a and n_b else None)


def _exact_cell(x, a: str, b: str) -> str:
    """'P(a > b) = 0.51 [0.24, 0.78], exact two-sided rank test p = 1 (5 v 5 runs): undecided' for an `evidence.ExactClaim`:
    the test decides (p <= 0.05), P(a > b) with its bootstrap CI is the effect size."""
    ci = f" [{x.poi.low:.2f}, {x.poi.high:.2f}]" if np.isfinite(x.poi.low) else ""
    return (f"P({a} > {b}) = {x.poi.point:.2f}{ci}, exact two-sided rank test p = {x.pvalue:.3g} ({x.runs[0]} v {x.runs[1]} runs): "
            f"{x.verdict}")


def return_statistics(scores: pd.DataFrame, trials: pd.DataFrame, variants: list[str], claims) -> list[str]:
    """The evidence reports' statistics on the return (one env: raw returns, no normalisation needed): per variant the
    IQM of the runs' scores (`evidence.run_scores`) with its 95% bootstrap CI, and P(A > B) with its CI for each claim's pair."""
    from . import evidence, stats

    if scores.empty:
        return []
    lines = ["## Return statistics (Agarwal et al. 2021)", "",
             f"A run's score is the mean return of its last {evidence.FINAL_EVALS} evaluations. IQM: the interquartile mean over "
             "runs, with a 95% bootstrap CI; P(A > B): the probability that a run of A scores higher than a run of B, with its "
             f"95% bootstrap CI (no interval below {evidence.MIN_RUNS} runs each). The return counts the action cost too, so a "
             "variant can score above another without reaching the flag more often: the success counts above decide the claims.", "",
             "| variant | runs | score IQM [95% CI] | mean score |", "|---|---|---|---|"]
    for variant in variants:
        v = scores[scores.variant == variant].score.to_numpy()
        if not len(v):
            continue
        if len(v) >= evidence.MIN_RUNS:
            ag = stats.aggregate_metrics({variant: v[:, None]}, reps=evidence.REPS, seed=0)[variant]["iqm"]
            cell = f"{ag.point:.2f} [{ag.low:.2f}, {ag.high:.2f}]"
        else:
            cell = f"{stats.iqm(v):.2f} (no CI: fewer than {evidence.MIN_RUNS} runs)"
        lines.append(f"| {variant} | {len(v)} | {cell} | {v.mean():.2f} |")
    lines.append("")
    norm = scores.assign(norm=scores.score)  # one env: P(X > Y) is the same on any monotone rescaling
    for c in claims:
        if not (norm.variant == c.a).any() or not (norm.variant == c.b).any():
            continue
        env = [norm.env.iloc[0]]
        x = evidence.claim_exact(norm, c.a, c.b, env)
        pair = trials[trials.variant.isin([c.a, c.b]) & (trials.status == "finished")]
        none_reached = not pair.reached_in_training.any() and not (pair.final_success > 0).any()
        why = (" (no seed of either reached the flag, in training or evaluation: their returns are the action cost alone, so this "
               "compares how hard they push, not how they explore)") if none_reached else ""
        lines.append(f"- On the return: {_exact_cell(x, c.a, c.b)}{why}")
    lines.append("")
    return lines


def outside_reference(scores: pd.DataFrame, variants: list[str], specs: list[TrialSpec], env_id: str, threshold: float) -> list[str]:
    """RL Zoo's tuned TD3 and DDPG on this task, gymnasium's solved threshold (`threshold`, from `env_facts`), and how many
    of our runs' scores (`evidence.run_scores`) reach it."""
    if env_id != RL_ZOO_REFERENCE["env_id"]:
        return []
    if threshold is None:
        raise ValueError(f"harness/conf/experiment/explore.yaml: env_facts.{env_id}.reward_threshold: missing; the outside reference needs it")
    ref = RL_ZOO_REFERENCE
    noise = {s.variant: s.config["algo"].get("expl_noise") for s in specs}  # every agent adds it (Multi-TD3 to its sampled head)
    ours = ", ".join(f"{v} sigma {n:g}" for v, n in noise.items() if n is not None)
    steps = ", ".join(f"{t:,}" for t in sorted({int(s.config["total_steps"]) for s in specs}))
    lines = ["## Outside reference", "",
             "RL Zoo (rl-baselines3-zoo's benchmark, one run each) reports "
             + " and ".join(f"{a} {r:.1f}" for a, r in ref["returns"].items())
             + f" on `{env_id}` after {ref['steps']:,} steps, with hyperparameters tuned for this task ({ref['noise']}). "
             f"Gymnasium registers the task as solved at a return of {threshold:g} (`reward_threshold`). Every variant here keeps "
             f"the paper's settings" + (f" (Gaussian action noise: {ours})" if ours else "") + f" and trains {steps} steps, so "
             "this table mixes two differences from RL Zoo's runs, untuned noise and fewer steps; it says where these runs stand "
             "against a published result on the same task, not why. Dotted lines in the return figure: RL Zoo's returns.", "",
             f"| variant | runs | runs with a score >= {threshold:g} | best run's score |", "|---|---|---|---|"]
    for variant in variants:
        v = scores[scores.variant == variant].score.to_numpy()
        if len(v):
            lines.append(f"| {variant} | {len(v)} | {int((v >= threshold).sum())} | {v.max():.2f} |")
    return [*lines, ""]


def explore_report(specs: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    from . import evidence, figures

    exp = load_experiment("explore", budget)
    variants = list(dict.fromkeys(s.variant for s in specs))
    envs = list(dict.fromkeys(s.env for s in specs))
    env_id = specs[0].config["env"]["id"] if specs else "?"
    facts = env_facts(exp, env_id)
    curves, trials = load_explore(specs)
    summary = summarise_success(trials, variants)
    steps = sorted({int(s.config["total_steps"]) for s in specs})
    run_keys = sorted({(int(s.config["total_steps"]), int(s.config["start_steps"]), int(s.config["eval_every"]), int(s.config["eval_episodes"]))
                       for s in specs})
    fig_dir = out / "figures"
    seeds = sorted({int(n) for n in trials.groupby("variant").size()}) if len(trials) else [0]
    note = (f"The `{budget}` budget's explore trials: {', '.join(f'{t:,}' for t in steps)} steps, {' or '.join(map(str, seeds))} seeds per "
            f"variant planned (the tables count the finished ones), {', '.join(sorted({str(k[3]) for k in run_keys}))} evaluation episodes. "
            + ("Seconds or minutes of training, to exercise the code: not evidence of anything." if budget in ("smoke", "ci") else
               "Early learning only: a verdict holds for this many steps, not for longer training; an undecided verdict means these "
               "runs cannot tell, not that the variants are equal."))
    parts = [provenance_block(exp.title, budget, trials, run_info, budget_note=note, targets=("explore",), extra=[
        f"- env: `{env_id}`" + (f" (+100 on reaching the flag, minus 0.1 x action^2 each step, {_episode_steps(facts)} steps per episode)"
                                 if env_id.startswith("MountainCarContinuous") else f" ({_episode_steps(facts)} steps per episode)") + "; "
        + "; ".join(f"{t:,} steps, {w:,} random warm-up steps, an evaluation every {e:,} steps over {n} episode(s)" for t, w, e, n in run_keys),
        f"- DBDDPG: {RECONSTRUCTION_NOTE}"]),
        "Every variant has the paper's settings (harness/conf/algo). An evaluation episode *succeeds* when it terminates, "
        "i.e. reaches the flag, before the time limit. A seed's *final policy reaches the goal* when at least "
        f"{SOLVED_FRACTION:.0%} of its last evaluation's episodes do. *First success* is the step at which a training "
        "episode first reached the flag (warm-up episodes included: their actions are uniform random for every variant); a seed "
        "where none did is *censored* at its last step: it is counted as censored, never as a number. Intervals for proportions "
        "are Wilson 95% score intervals.", ""]
    if exp.get("scope"):
        parts += [f"Scope: {exp.scope}", ""]

    parts += ["## Final success rate", "",
              "| variant | seeds finished | seeds whose final policy reaches the goal | 95% CI | final-evaluation episodes that reach it "
              "(pooled over seeds) | 95% CI | mean over seeds |", "|---|---|---|---|---|---|---|"]
    for r in summary.itertuples():
        parts.append(f"| {r.variant} | {r.finished} | {r.solved} of {r.n} | {_ci(r.solved_ci)} | {r.successes} of {r.episodes} "
                     f"| {_ci(r.success_ci)} | {_pct(r.mean_final_success)} |")
    parts += ["", "The pooled-episode interval treats the episodes as independent; episodes of one seed share one policy, so the "
              "seed interval is the one to read.", ""]

    fig_first = first_success_plot(trials, variants, fig_dir / "explore_first_success.png")
    parts += ["## First success in training", "",
              f"![first success]({fig_first.relative_to(out)})", "",
              "| variant | seeds that reached the goal in training | median first-success step among them | Kaplan-Meier median "
              "| censored seeds | first-success steps |", "|---|---|---|---|---|---|"]
    for r in summary.itertuples():
        censored_at = "; ".join(_steps(t) for t in r.censored_at)
        km = _steps(r.km_median) if not _missing(r.km_median) else (f"not reached (> {censored_at})" if r.censored else "n/a")
        seeds = "; ".join(_steps(t) for t in r.first_steps) or "none"
        parts.append(f"| {r.variant} | {r.reached} of {r.known} | {'n/a' if _missing(r.median_first) else _steps(r.median_first)} | {km} "
                     f"| {r.censored}" + (f" (censored at {censored_at})" if r.censored else "") + f" | {seeds} |")
    parts.append("")

    refs = ({f"RL Zoo {a}, {RL_ZOO_REFERENCE['steps'] // 1000}k steps, tuned noise (1 run)": {env: r for env in envs}
             for a, r in RL_ZOO_REFERENCE["returns"].items()} if env_id == RL_ZOO_REFERENCE["env_id"] else None)
    fig_curves = figures.curves(curves, envs, fig_dir / "explore_returns.png",
                                "Evaluation return (mean, 95% bootstrap CI; dashed: best trial" + ("; dotted: RL Zoo)" if refs else ")"), refs)
    parts += ["## Return over training", "", f"![returns]({fig_curves.relative_to(out)})", ""]

    scores = evidence.run_scores(curves, trials)
    parts += return_statistics(scores, trials, variants, exp.get("claims") or [])
    parts += outside_reference(scores, variants, specs, env_id, facts.get("reward_threshold"))

    visits = load_visits(trials, variants)
    if visits:
        fig_heat = heatmaps(visits, variants, env_id, fig_dir / "explore_visits.png", _goal(facts))
        parts += ["## Where the training data lies", "",
                  "Each panel: the replay buffer's observations at the end of training (warm-up included), summed over the "
                  "variant's seeds, on the same bins and the same logarithmic colour scale; blank bins were never visited.", "",
                  f"![visits]({fig_heat.relative_to(out)})", ""]
    spread = load_head_spread(trials)
    parts += exploration_numbers(trials, variants, exp.get("claims") or [], _goal(facts), spread)
    if len(spread):
        fig_spread = head_spread_plot(spread, variants, fig_dir / "explore_head_spread.png")
        parts += ["## Head spread (Multi-TD3)", "",
                  "How far apart the heads act: the mean pairwise L2 distance between the N heads' actions on each training "
                  "minibatch (from the actor loss's own actions; logged every `log_every` steps). Thompson sampling can only "
                  "explore as far as the heads disagree; the penalty (beta > 0) pushes them apart.", "",
                  f"![head spread]({fig_spread.relative_to(out)})", ""]

    parts += ["## Claims", "",
              f"Each claim compares two variants' seed counts with one-sided Fisher exact tests: *supported* when p < {ALPHA} in "
              "its direction, *contradicted* when p < {ALPHA} the other way, *undecided* otherwise.".replace("{ALPHA}", str(ALPHA))
              + f" That is {2 * len(exp.get('claims') or [])} tests at {ALPHA} each; the Holm-adjusted p-values over them, in the "
              "claimed direction, follow the lines.", ""]
    decided = {}
    for c in exp.get("claims") or []:
        for measure in ("solved", "reached"):
            line, p = claim_test(c.text, c.a, c.b, summary, measure)
            parts.append(line)
            if p is not None:
                decided[f"{c.a} over {c.b}, {'final policy' if measure == 'solved' else 'in training'}"] = p
    from . import holm_lines

    parts += holm_lines(decided, "this report tests (one-sided Fisher, claimed direction)")
    parts += ["", f"Steps per trial: {', '.join(_steps(t) for t in steps)}. With this few steps and seeds, *undecided* is the "
              "expected verdict unless the variants differ a lot; it says this budget cannot tell, not that they are equal.", "",
              failures_section(trials)]
    return _write(out / "explore.md", parts)
