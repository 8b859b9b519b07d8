"""Report kind `returns` (Fig. 2): return over training of any set of variants on any set of envs, and its claims.

Each run's score is the mean of its last evaluations (`evidence.run_scores`). Per env it is normalised by the
experiment's reference (`normalisation: <name>`, `harness/conf/reference/<name>.yaml`: low, high, and where each comes
from). An env the reference does not list has no common scale: the report says so, and its statistics stay on raw returns
(a rank test within each env needs none; an aggregate over several envs is left out).

Tests a claim may name: `rank` (the exact rank test of `evidence.claim_exact`, in the Holm family) and `gain_difference`
(a's gain over a_base against b's over b_base, by its bootstrap interval; outside the family). `checks:` (outside
references) are decided by the rank test too, outside the family, worded by their `meaning`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from . import claims as claims_mod
from . import evidence, figures, header, stats
from .claims import Decision, flip, title
from .loader import summarise
from .sections import EXACT_RULE, diverged_section, exact_text, failures_section, holm_lines, note_lines, summary_table
from .spec import Records, Rendered, Spec, figure_alt

METRICS = ("score",)  # the mean of a run's last FINAL_EVALS evaluations, normalised per env where a reference has the env


@dataclass(frozen=True)
class Data:
    """What the claims of one returns report are decided on."""

    norm: pd.DataFrame  # one row per finished run: env, variant, seed, score, norm
    variants: list[str]  # the variants with trials in the plan, in order
    envs: list[str]  # the envs with trials in the plan, in order
    pooled: bool  # every env has a reference: scores of several envs share one scale


def _not_run(claim, data: Data, *keys: str) -> bool:
    return any(claim.get(k) not in data.variants for k in keys)


def _envs(claim, data: Data, *variants: str) -> list[str]:
    on = evidence.envs_of(data.norm, *variants)
    listed = claim.get("envs", "shared")
    return on if listed == "shared" else [e for e in on if e in listed]


def rank(claim, data: Data) -> Decision:
    """"a beats b" by the exact rank test over the envs both ran on (pooled within envs), with a line per env."""
    t, x, y = title(claim), claim.a, claim.b
    if _not_run(claim, data, "a", "b"):
        return Decision([f"- {t}: undecided (not run at this budget)"])
    on = _envs(claim, data, x, y)
    if not on:
        return Decision([f"- {t}: undecided (no finished runs of both yet)"])
    c = evidence.claim_exact(data.norm, x, y, on)
    if c is None:  # runs on every env, but no seed that every env has: nothing to pair within envs
        return Decision([f"- {t}: undecided (no seed of both finished on every one of {', '.join(on)})"])
    per_env = "; ".join(f"{e}: {exact_text(evidence.claim_exact(data.norm, x, y, [e]), x, y)}" for e in on) if len(on) > 1 else ""
    missing = [e for e in data.envs if e not in on]
    scope = f"; on {', '.join(on)} only, {', '.join(missing)} not run (or not finished) for both" if missing else ""
    pooled = "Pooled over " + ", ".join(on) + " (within-env permutations)" if len(on) > 1 else "On " + on[0]
    line = f"- {t}: **{flip(c.verdict, claim)}**{scope}. {pooled}: {exact_text(c, x, y)}" + (f"; per env: {per_env}" if per_env else "")
    bound, take = evidence.rules_out(c, x, y), evidence.what_it_would_take(data.norm, x, y, on, c)
    return Decision([line, *([bound] if bound else []), *([take] if take else [])], {f"({claim.id})": c.pvalue})


def gain_difference(claim, data: Data) -> Decision:
    """a's normalised IQM gain over a_base against b's over b_base, decided by its 95% stratified bootstrap interval."""
    t = title(claim)
    keys = ("a", "a_base", "b", "b_base")
    if _not_run(claim, data, *keys):
        return Decision([f"- {t}: undecided (not run at this budget)"])
    on = _envs(claim, data, *(claim[k] for k in keys))
    if len(on) > 1 and not data.pooled:
        return Decision([f"- {t}: undecided (raw returns of several envs share no scale: no normalisation reference for them)"])
    mats = evidence.gain_matrices(data.norm, claim.a, claim.a_base, claim.b, claim.b_base, on) if on else None
    if mats is None:
        return Decision([f"- {t}: undecided (fewer than {evidence.MIN_RUNS} runs per algorithm)"])
    g = evidence.gain_difference(data.norm, claim.a, claim.a_base, claim.b, claim.b_base, on, reps=evidence.GAIN_REPS)
    formula = claim.get("formula") or f"(IQM({claim.a}) - IQM({claim.a_base})) - (IQM({claim.b}) - IQM({claim.b_base}))"
    line = (f"- {t}: **{flip(evidence.verdict_interval(g.low, g.high), claim)}** "
            f"(a difference of gains has no exact rank test: decided by its 95% stratified bootstrap CI, {evidence.GAIN_REPS:,} "
            f"samples, supported above 0, contradicted below; its bootstrap p (twice the smaller share of samples on either "
            f"side of 0) is not exact, so it is not in the Holm family). "
            f"{formula} = {g.point:+.3f} "
            f"[95% CI {g.low:+.3f}, {g.high:+.3f}] in {'normalised score' if data.pooled else 'return'}, over {', '.join(on)}; "
            f"bootstrap p {_bootstrap_p(g.pvalue)}")
    take = evidence.gain_what_it_would_take(mats, g)
    bound = (f"  - rules out a difference of gains below {g.low:+.3f} or above {g.high:+.3f} (outside its 95% stratified "
             "bootstrap interval)") if evidence.verdict_interval(g.low, g.high) == "undecided" else None
    return Decision([line, *([bound] if bound else []), *([take] if take else [])])


def _bootstrap_p(p: float) -> str:
    """`= 0.0212`, or `< 0.0001` when every bootstrap sample lies on one side of 0 (the samples cannot say less)."""
    return f"< {1 / evidence.GAIN_REPS:g}" if p == 0 else f"= {p:.3g}"


def outside_check(claim, data: Data) -> Decision:
    """An outside reference (our variant against another library's), by the rank test, worded by the check's `meaning`."""
    x, y = claim.a, claim.b
    if _not_run(claim, data, "a", "b"):
        return Decision([])
    on = _envs(claim, data, x, y)
    if not on:
        return Decision([f"- Outside reference ({claim.text}): not run yet"])
    c = evidence.claim_exact(data.norm, x, y, on)
    if c is None:
        return Decision([f"- Outside reference, {claim.text}: undecided (no seed of both finished on every one of {', '.join(on)})"])
    labels = list(claim.get("labels") or [x, y])
    bound = evidence.rules_out(c, labels[0], labels[1])  # "no difference detected" still says how large one may be
    return Decision([f"- Outside reference, {claim.text} (not a claim of the paper; outside the Holm family) on "
                     f"{', '.join(on)}: {claim.meaning[flip(c.verdict, claim)]}; {exact_text(c, labels[0], labels[1])}",
                     *([bound] if bound else [])])


TESTS = {"rank": rank, "gain_difference": gain_difference}
CHECKS = {"rank": outside_check}


# --- sections --------------------------------------------------------------------------------------------------------
def _run_keys_line(specs) -> str | None:
    if not specs:
        return None
    c = specs[0].config
    return (f"- per trial: {c['total_steps']:,} steps ({c['start_steps']:,} random warm-up), evaluation every "
            f"{c['eval_every']:,} steps over {c['eval_episodes']} seeded greedy episodes, precision {c['precision']}")


def _reference_high(spec: Spec) -> dict:
    ref = spec.references.get(spec.name)
    return dict(ref.high) if ref is not None and ref.get("high") else {}


def _normalisation_note(spec: Spec, envs: list[str], pooled: bool) -> str:
    ref = spec.references.get(spec.name)
    if pooled:
        return str(ref.note)
    missing = [e for e in envs if e not in _reference_high(spec)]
    named = f" (`harness/conf/reference/{spec.experiment.normalisation}.yaml`)" if ref is not None else ""
    return (f"No normalisation reference{named} for {', '.join(missing)}: every statistic below is on raw returns, not "
            "normalised scores. A rank test on one env, or within each env, needs no common scale; an aggregate over several "
            "envs would, so it is left out.")


def statistics_section(norm: pd.DataFrame, variants: list[str], spec: Spec, pooled: bool) -> tuple[list[str], dict]:
    """IQM per env and over the envs, the performance profiles, and the scores they rest on (`<output>_scores.csv`)."""
    envs = list(dict.fromkeys(norm.env))
    csv = f"{spec.output}_scores.csv"  # the numbers every statistic below rests on, in the cross-check's format
    files: dict = {csv: norm.rename(columns={"variant": "algorithm", "env": "task", "seed": "run", "score": "raw_score"})
                   .assign(score=norm.norm)[["algorithm", "task", "run", "score", "raw_score", "step0", "final_step"]].to_csv(index=False)}
    scale = "normalised scores" if pooled else "raw returns"
    parts = ["## Statistics (Agarwal et al. 2021)", "", _normalisation_note(spec, envs, pooled),
             f"IQM: interquartile mean of the {scale}, with a 95% stratified bootstrap CI ({evidence.REPS} samples; runs "
             "resampled within each env). The same definitions as the `rliable` package, checked against it by `nox -s crosscheck`; "
             f"the scores are in `{csv}` (`nox -s crosscheck -- {Path(spec.out) / csv}` checks these very numbers).", "",
             *evidence.iqm_table(norm, variants, pooled), ""]
    everywhere = [v for v in variants if evidence.envs_of(norm, v) == envs]
    mats = {v: evidence.score_matrix(norm, v, envs) for v in everywhere} if pooled or len(envs) == 1 else {}
    mats = {v: m for v, m in mats.items() if m is not None and len(m) >= 2}
    if mats:
        ref = spec.references.get(spec.name)
        axis = str(ref.get("axis")) if ref is not None and pooled else "raw return"
        files[f"figures/{spec.output}_profiles.png"] = figures.performance_profiles(
            stats.performance_profile(mats, reps=evidence.REPS, seed=0), f"Performance profiles over {', '.join(envs)}", axis)
        parts += [f"![performance profiles](figures/{spec.output}_profiles.png)", "",
                  f"Performance profile: the fraction of runs (over every env) whose {'normalised score' if pooled else 'return'} "
                  "exceeds tau, with 95% stratified bootstrap bands; variants that ran on every env only.", ""]
    return parts, files


def _precondition(exp, data: Data, learned: dict) -> list[str]:
    base = exp.get("precondition")
    if not base or base not in data.variants:
        return []
    not_learned = [e for e in data.envs if not learned.get((e, base), False)]
    return [f"- Precondition, {base} has learned on every env: {'yes' if not not_learned else 'NO on ' + ', '.join(not_learned)} "
            "(the gain's 95% CI above 0, table above). " + ("" if not not_learned else "Verdicts on those envs say little.")]


def claims_section(exp, data: Data, learned: dict, budget: str, note: str) -> list[str]:
    """The claims check: the precondition, each claim by its test, the Holm line over the rank tests, then the checks."""
    intro = str(exp.get("claims_intro") or "One line per claim, on the {scale}, over the envs both variants ran on, {exact_rule}")
    scale = "normalised scores" if data.pooled else "raw returns (no normalisation reference: see Statistics)"
    lines = ["## Claims check", "", intro.format(exact_rule=EXACT_RULE, scale=scale), "", *_precondition(exp, data, learned)]
    claim_lines, family = claims_mod.decide(exp.get("claims"), TESTS, data)
    lines += claim_lines + ([f"- {exp.see_also}"] if exp.get("see_also") else []) + holm_lines(family, "this report tests exactly")
    lines += claims_mod.decide(exp.get("checks"), CHECKS, data)[0]
    return lines + ["", f"Budget `{budget}`: {note}" if note else "", ""]


def separation_pairs(exp) -> list[tuple[str, str, str]]:
    return [(title(c), c.a, c.b) for c in exp.get("claims") or [] if c.get("separation")]


def _figure(curves, envs, spec: Spec) -> tuple[str, object]:
    ref = spec.references.get(spec.name)
    lines = {str(k): dict(v) for k, v in (ref.get("lines") or {}).items()} if ref is not None else None
    title = spec.experiment.get("figure_title") or f"{figure_alt(spec.title)}: evaluation return (mean, 95% bootstrap CI; dashed: best trial)"
    return f"figures/{spec.output}.png", figures.curves(curves, envs, str(title), lines)


def render(records: Records, spec: Spec) -> Rendered:
    exp, specs = spec.experiment, records.specs[spec.name]
    curves, trials = records.frames[spec.name]
    envs = list(dict.fromkeys(s.env for s in specs))
    variants = list(dict.fromkeys(s.variant for s in specs))
    path, fig = _figure(curves, envs, spec)
    files = {path: fig}
    extra = note_lines(exp.get("notes"), trials, _run_keys_line(specs))
    parts = [header.block(spec.title, spec.budget, spec.budget_note, records.context, trials, extra, targets=spec.targets),
             str(exp.get("intro") or "Solid lines: mean over trials with a 95% bootstrap CI band; dashed lines: the best trial."), "",
             f"![{figure_alt(spec.title)}]({path})", "",
             "## Final return (last evaluation)", "", summary_table(summarise(trials), "final return"), ""]
    scores = evidence.run_scores(curves, trials)
    if len(scores):
        learn_lines, learned = evidence.learning_table(scores)
        parts += ["## Has learning happened?", "",
                  f"Each run's score is the mean of its last {evidence.FINAL_EVALS} evaluations; its step-0 return is that of the "
                  "untrained policy. Gain: score minus step-0 return, per run, with a 95% bootstrap CI over runs.", "",
                  *learn_lines, ""]
        high = _reference_high(spec)
        pooled = all(e in high for e in envs)
        norm = evidence.normalised(scores, high)
        stat_lines, stat_files = statistics_section(norm, variants, spec, pooled)
        parts += stat_lines
        files.update(stat_files)
        parts += claims_section(exp, Data(norm, variants, envs, pooled), learned, spec.budget, spec.budget_note)
    if spec.separation:
        from . import separation

        sep_lines, sep_files = separation.section(curves, separation_pairs(exp), envs, spec.output)
        parts += sep_lines
        files.update(sep_files)
    parts += [diverged_section(trials), failures_section(trials)]
    return Rendered("\n".join(parts).rstrip() + "\n", files)
