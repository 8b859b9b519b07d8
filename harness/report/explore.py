"""Report kind `explore` (deep exploration on a sparse-reward task): success rates, first success, visited states.

What each trial's run directory gives, and the definitions the report uses, are in `explore_data`. Tests a claim may name:
`fisher` ("a reaches the goal in more seeds than b": one-sided Fisher exact tests of the seed counts, once per measure in
`metrics`: `solved`, the final policy reaches the goal; `reached`, the goal was reached in training), in the Holm family.
The outside reference (published returns on the task, and the return the task counts as solved) is the yaml's
`outside_reference` and `env_facts`.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .. import experiment
from ..runner import TrialSpec
from ..status import FINISHED
from . import evidence, figures, header, stats, survival
from .claims import Decision, decide
from .explore_data import SOLVED_FRACTION, exploration_per_run, load_head_spread, load_visits, summarise_success
from .explore_figures import first_success_plot, head_spread_plot, heatmaps
from .sections import failures_section, holm_lines, note_lines
from .spec import Records, Rendered, Spec
from .stats import ALPHA, bootstrap_ci, bound_text, fisher_verdict, smallest_decisive_count
from .text import fmt

METRICS = ("solved", "reached")


def exploration_numbers(trials: pd.DataFrame, variants: list[str], claims, goal: float | None, spread: pd.DataFrame | None = None) -> list[str]:
    """The heatmaps and the head-spread plot in numbers: per variant the bins visited, the farthest position reached and
    the mean head spread (mean over seeds, 95% bootstrap CI), and P(A > B) on them for each claim's pair."""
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


def _pct(x: float) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:.0f}%"


def _ci(ci: tuple[float, float]) -> str:
    return "n/a" if not np.isfinite(ci[0]) else f"[{_pct(ci[0])}, {_pct(ci[1])}]"


def _steps(x) -> str:
    return f"{int(x):,}"


def _missing(x) -> bool:
    """None or NaN (pandas turns a None in a numeric column into NaN)."""
    return x is None or (isinstance(x, float) and math.isnan(x))


def fisher_line(text: str, a: str, b: str, summary: pd.DataFrame, measure: str) -> tuple[str, float | None]:
    """(the verdict line, the one-sided Fisher p in the claimed direction, None when there is nothing to test). `measure`:
    "solved" (final policy) or "reached" (training), counted over the variants' finished seeds."""
    ra, rb = summary[summary.variant == a], summary[summary.variant == b]
    what = {"solved": f"final policy reaches the goal (>= {SOLVED_FRACTION:.0%} of the last evaluation's episodes)",
            "reached": "reached the goal at least once in training"}[measure]
    if ra.empty or rb.empty:
        return f"- **{text}** ({what}): **undecided at this budget**: {a if ra.empty else b} has no trials here.", None
    ra, rb = ra.iloc[0], rb.iloc[0]
    n_a, n_b = (int(r.n) if measure == "solved" else int(r.known) for r in (ra, rb))
    k_a, k_b = int(ra[measure]), int(rb[measure])
    verdict, p_more, p_less = fisher_verdict(k_a, n_a, k_b, n_b)
    nums = (f"{a}: {k_a} of {n_a} seeds, {b}: {k_b} of {n_b}; one-sided Fisher exact p = {fmt(p_more, 3)} ({a} more often), "
            f"p = {fmt(p_less, 3)} ({b} more often); p < {ALPHA} decides")
    if n_a == 0 or n_b == 0:
        nums = f"{a}: {k_a} of {n_a} seeds, {b}: {k_b} of {n_b}: no finished seeds to compare"
    elif k_a == 0 and k_b == 0:
        k_min = smallest_decisive_count(n_a, n_b)
        nums += (f". No seed of either variant reached the goal, so the test has nothing to compare; with these seeds, {a} would "
                 + (f"need at least {k_min} of {n_a} against {b}'s 0 for p < {ALPHA}" if k_min else f"not reach p < {ALPHA} even at {n_a} of {n_a}"))
    if verdict == "undecided" and n_a and n_b:
        nums += "; it " + bound_text(k_a, n_a, k_b, n_b, p_more, p_less).replace("solve rates", "success rates")
    return f"- **{text}** ({what}): **{verdict} at this budget**. {nums}.", (p_more if n_a and n_b else None)


def fisher(claim, summary: pd.DataFrame) -> Decision:
    """"a reaches the goal in more seeds than b", once per measure of the claim's `metrics` (default: both)."""
    d = Decision([])
    for measure in claim.get("metrics") or METRICS:
        line, p = fisher_line(claim.text, claim.a, claim.b, summary, measure)
        d.lines.append(line)
        if p is not None:
            d.family[f"{claim.a} over {claim.b}, {'final policy' if measure == 'solved' else 'in training'}"] = p
    return d


TESTS = {"fisher": fisher}


def _exact_cell(x, a: str, b: str) -> str:
    """'P(a > b) = 0.51 [0.24, 0.78], exact two-sided rank test p = 1 (5 v 5 runs): undecided' for an `evidence.ExactClaim`:
    the test decides (p <= 0.05), P(a > b) with its bootstrap CI is the effect size."""
    ci = f" [{x.poi.low:.2f}, {x.poi.high:.2f}]" if np.isfinite(x.poi.low) else ""
    return (f"P({a} > {b}) = {x.poi.point:.2f}{ci}, exact two-sided rank test p = {x.pvalue:.3g} ({x.runs[0]} v {x.runs[1]} runs): "
            f"{x.verdict}")


def return_statistics(scores: pd.DataFrame, trials: pd.DataFrame, variants: list[str], claims) -> list[str]:
    """The evidence reports' statistics on the return (one env: raw returns, no normalisation needed): per variant the
    IQM of the runs' scores (`evidence.run_scores`) with its 95% bootstrap CI, and P(A > B) with its CI for each claim's pair."""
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
        pair = trials[trials.variant.isin([c.a, c.b]) & (trials.status == FINISHED)]
        none_reached = not pair.reached_in_training.any() and not (pair.final_success > 0).any()
        why = (" (no seed of either reached the flag, in training or evaluation: their returns are the action cost alone, so this "
               "compares how hard they push, not how they explore)") if none_reached else ""
        lines.append(f"- On the return: {_exact_cell(x, c.a, c.b)}{why}")
    lines.append("")
    return lines


def _added_noise(algo: dict) -> float | None:
    """The Gaussian action noise a variant's agent adds on top of its policy (its `expl_noise`), or None where it adds none:
    a stochastic policy explores by its own sampling unless its class asks (`Agent.adds_exploration_noise`); an outside
    library's algorithm (SB3's TD3) is asked by its config alone."""
    import algorithms

    from ..outside_names import OUTSIDE_ALGOS

    sigma = algo.get("expl_noise")
    if sigma is None or algo["name"] in OUTSIDE_ALGOS:
        return sigma
    return sigma if algorithms.adds_exploration_noise(algo["name"]) else None  # torch only for a plugin


def outside_reference(scores: pd.DataFrame, variants: list[str], specs: list[TrialSpec], env_id: str, threshold: float | None,
                      ref) -> list[str]:
    """The experiment's `outside_reference` (published returns on this task, with the steps and noise they took), the task's
    solved threshold (`threshold`, from `env_facts`; the plan refuses a reference without one), and how many of our runs'
    scores (`evidence.run_scores`) reach it."""
    if ref is None or env_id != ref["env_id"] or threshold is None:
        return []
    noise = {s.variant: _added_noise(s.config["algo"]) for s in specs}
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



# --- the report ---------------------------------------------------------------------------------------------------------
def _run_keys(specs: list[TrialSpec]) -> list[tuple[int, int, int, int]]:
    return sorted({(int(s.config["total_steps"]), int(s.config["start_steps"]), int(s.config["eval_every"]), int(s.config["eval_episodes"]))
                   for s in specs})


def _budget_note(budget: str, specs: list[TrialSpec], trials: pd.DataFrame) -> str:
    steps = sorted({int(s.config["total_steps"]) for s in specs})
    seeds = sorted({int(n) for n in trials.groupby("variant").size()}) if len(trials) else [0]
    episodes = ", ".join(sorted({str(k[3]) for k in _run_keys(specs)}))
    return (f"The `{budget}` budget's explore trials: {', '.join(f'{t:,}' for t in steps)} steps, {' or '.join(map(str, seeds))} seeds per "
            f"variant planned (the tables count the finished ones), {episodes} evaluation episodes. "
            + ("Seconds or minutes of training, to exercise the code: not evidence of anything." if budget in ("smoke", "ci") else
               "Early learning only: a verdict holds for this many steps, not for longer training; an undecided verdict means these "
               "runs cannot tell, not that the variants are equal."))


def _env_line(env_id: str, facts: dict, specs: list[TrialSpec], exp) -> str:
    about = (exp.get("env_about") or {}).get(env_id)
    steps = _episode_steps(facts)
    return (f"- env: `{env_id}`" + (f" ({about}, {steps} steps per episode)" if about else f" ({steps} steps per episode)") + "; "
            + "; ".join(f"{t:,} steps, {w:,} random warm-up steps, an evaluation every {e:,} steps over {n} episode(s)"
                        for t, w, e, n in _run_keys(specs)))


INTRO = ("Every variant has the paper's settings (harness/conf/algo). An evaluation episode *succeeds* when it terminates, "
         "i.e. reaches the flag, before the time limit. A seed's *final policy reaches the goal* when at least "
         f"{SOLVED_FRACTION:.0%} of its last evaluation's episodes do. *First success* is the step at which a training "
         "episode first reached the flag (warm-up episodes included: their actions are uniform random for every variant); a seed "
         "where none did is *censored* at its last step: it is counted as censored, never as a number. Intervals for proportions "
         "are Wilson 95% score intervals.")


def _power(summary: pd.DataFrame, trials: pd.DataFrame) -> list[str]:
    """What this design can decide at all, before any result: the fewest successes a claim needs against none, and the
    success probability at which it would find that with 80% power (exact binomial power of the same Fisher test)."""
    finished = summary[summary.n > 0]
    if not len(finished):
        return []
    n = int(finished.n.min())
    k_min, rate = smallest_decisive_count(n, n), survival.detectable_rate(n, n, 0.0)
    reached = int(summary.reached.sum())
    need = f"at least {k_min} of {n} seeds against 0 of {n}" if k_min else f"more than {n} seeds (not even {n} of {n} against 0 decides)"
    power = (f"it has 80% power only where a variant reaches the goal with probability {rate:.2f} or more per seed"
             if rate is not None else "no success rate gives it 80% power")
    return [f"**What this design can detect.** With {n} seeds a side, a one-sided Fisher test at alpha = {ALPHA} decides \"A "
            f"reaches the goal in more seeds than B\" only from {need}; {power} (`survival.fisher_power`, exact), against a "
            f"variant that never does. {reached} of {int(summary.finished.sum())} finished runs reached the goal even once in "
            "training. The deep-exploration test that can decide is DeepSea at growing depth (`reproduce deep_sea`, report "
            "`deep_sea.md`).", ""]


def _final_success(summary: pd.DataFrame) -> list[str]:
    parts = ["## Final success rate", "",
             "| variant | seeds finished | seeds whose final policy reaches the goal | 95% CI | final-evaluation episodes that reach it "
             "(pooled over seeds) | 95% CI | mean over seeds |", "|---|---|---|---|---|---|---|"]
    for r in summary.itertuples():
        parts.append(f"| {r.variant} | {r.finished} | {r.solved} of {r.n} | {_ci(r.solved_ci)} | {r.successes} of {r.episodes} "
                     f"| {_ci(r.success_ci)} | {_pct(r.mean_final_success)} |")
    return parts + ["", "The pooled-episode interval treats the episodes as independent; episodes of one seed share one policy, so the "
                    "seed interval is the one to read.", ""]


def _first_success_row(r) -> str:
    censored_at = "; ".join(_steps(t) for t in r.censored_at)
    km = _steps(r.km_median) if not _missing(r.km_median) else (f"not reached (> {censored_at})" if r.censored else "n/a")
    seeds = "; ".join(_steps(t) for t in r.first_steps) or "none"
    return (f"| {r.variant} | {r.reached} of {r.known} | {'n/a' if _missing(r.median_first) else _steps(r.median_first)} | {km} "
            f"| {r.censored}" + (f" (censored at {censored_at})" if r.censored else "") + f" | {seeds} |")


def _first_success(summary: pd.DataFrame, trials: pd.DataFrame, variants: list[str], stem: str) -> tuple[list[str], dict]:
    path = f"figures/{stem}_first_success.png"
    return (["## First success in training", "", f"![first success]({path})", "",
             "| variant | seeds that reached the goal in training | median first-success step among them | Kaplan-Meier median "
             "| censored seeds | first-success steps |", "|---|---|---|---|---|---|",
             *[_first_success_row(r) for r in summary.itertuples()], ""], {path: first_success_plot(trials, variants)})


def _returns(curves: pd.DataFrame, envs: list[str], env_id: str, ref, stem: str) -> tuple[list[str], dict]:
    lines = ({f"RL Zoo {a}, {int(ref['steps']) // 1000}k steps, tuned noise (1 run)": {env: r for env in envs}
              for a, r in ref["returns"].items()} if ref is not None and env_id == ref["env_id"] else None)
    path = f"figures/{stem}_returns.png"
    fig = figures.curves(curves, envs, "Evaluation return (mean, 95% bootstrap CI; dashed: best trial" + ("; dotted: RL Zoo)" if lines else ")"), lines)
    return ["## Return over training", "", f"![returns]({path})", ""], {path: fig}


def _visits(trials: pd.DataFrame, variants: list[str], env_id: str, facts: dict, stem: str) -> tuple[list[str], dict]:
    visits = load_visits(trials, variants)
    if not visits:
        return [], {}
    path = f"figures/{stem}_visits.png"
    return (["## Where the training data lies", "",
             "Each panel: the replay buffer's observations at the end of training (warm-up included), summed over the "
             "variant's seeds, on the same bins and the same logarithmic colour scale; blank bins were never visited.", "",
             f"![visits]({path})", ""], {path: heatmaps(visits, variants, env_id, _goal(facts))})


def _head_spread(spread: pd.DataFrame, variants: list[str], stem: str) -> tuple[list[str], dict]:
    if not len(spread):
        return [], {}
    path = f"figures/{stem}_head_spread.png"
    return (["## Head spread (Multi-TD3)", "",
             "How far apart the heads act: the mean pairwise L2 distance between the N heads' actions on each training "
             "minibatch (from the actor loss's own actions; logged every `log_every` steps). Thompson sampling can only "
             "explore as far as the heads disagree; the penalty (beta > 0) pushes them apart.", "",
             f"![head spread]({path})", ""], {path: head_spread_plot(spread, variants)})


def _claims(claims, summary: pd.DataFrame) -> list[str]:
    n_tests = sum(len(c.get("metrics") or METRICS) for c in claims)
    lines, family = decide(claims, TESTS, summary)
    return ["## Claims", "",
            f"Each claim compares two variants' seed counts with one-sided Fisher exact tests: *supported* when p < {ALPHA} in "
            f"its direction, *contradicted* when p < {ALPHA} the other way, *undecided* otherwise. That is {n_tests} tests at "
            f"{ALPHA} each; the Holm-adjusted p-values over them, in the claimed direction, follow the lines.", "",
            *lines, *holm_lines(family, "this report tests (one-sided Fisher, claimed direction)")]


def render(records: Records, spec: Spec) -> Rendered:
    exp, specs, stem = spec.experiment, records.specs[spec.name], spec.output
    curves, trials = records.frames[spec.name]
    variants = list(dict.fromkeys(s.variant for s in specs))
    envs = list(dict.fromkeys(s.env for s in specs))
    env_id = specs[0].config["env"]["id"] if specs else "?"
    facts, ref, claims = env_facts(exp, env_id), exp.get("outside_reference"), list(exp.get("claims") or [])
    summary = summarise_success(trials, variants)
    extra = [_env_line(env_id, facts, specs, exp), *note_lines(exp.get("notes"), trials)]
    parts = [header.block(spec.title, spec.budget, _budget_note(spec.budget, specs, trials), records.context, trials, extra,
                          targets=spec.targets), *_power(summary, trials), INTRO, ""]
    parts += [f"Scope: {exp.scope}", ""] if exp.get("scope") else []
    parts += _final_success(summary)
    files: dict = {}
    scores = evidence.run_scores(curves, trials)
    spread = load_head_spread(trials)
    for lines, figs in (_first_success(summary, trials, variants, stem), _returns(curves, envs, env_id, ref, stem),
                        (return_statistics(scores, trials, variants, claims) + outside_reference(
                            scores, variants, specs, env_id, facts.get("reward_threshold"), ref), {}),
                        _visits(trials, variants, env_id, facts, stem),
                        (exploration_numbers(trials, variants, claims, _goal(facts), spread), {}),
                        _head_spread(spread, variants, stem)):
        parts += lines
        files.update(figs)
    steps = sorted({int(s.config["total_steps"]) for s in specs})
    parts += _claims(claims, summary)
    parts += ["", f"Steps per trial: {', '.join(_steps(t) for t in steps)}. With this few steps and seeds, *undecided* is the "
              "expected verdict unless the variants differ a lot; it says this budget cannot tell, not that they are equal.", "",
              failures_section(trials)]
    return Rendered("\n".join(parts).rstrip() + "\n", files)


def check(spec: Spec) -> None:
    """Before any work: an outside reference on the report's env needs the env's solved threshold in `env_facts`."""
    from algorithms.config import ConfigError

    exp = spec.experiment
    ref = exp.get("outside_reference")
    if ref is not None and env_facts(exp, ref["env_id"]).get("reward_threshold") is None:
        raise ConfigError(f"{experiment.where(spec.name)}: env_facts.{ref['env_id']}.reward_threshold: missing; the "
                          "outside reference needs it (the return the task counts as solved)")
