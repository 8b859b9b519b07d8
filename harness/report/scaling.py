"""Report kind `scaling`: how long each variant takes to solve a family of envs that lie on a scale (DeepSea's depth),
with the runs never solved counted as censored, not dropped. What it reads and how it tests: `scaling_data`.

The experiment yaml gives, besides its variants and claims, `scale`: `name` (the axis, e.g. "depth N"), `values` (env ->
its place on the axis), `episode_steps` (env -> steps an episode, to state the budget in episodes before any run),
`random_success_base` (uniformly random actions succeed in an episode with probability base^scale: the dithering
floor, in closed form) and `env_about` (a sentence on the task). The report: a first paragraph of what to conclude, the
design (scales with the chance of random actions, variants, seeds, budget, the smallest difference the design detects),
the solve table, the scaling figure, Kaplan-Meier curves, head spread, the claims with their p and Holm p, the cost.
"""

from __future__ import annotations

import math

import pandas as pd

from .. import experiment
from . import header, survival
from .claims import decide
from .scaling_data import ALPHA, METRICS, TESTS, checked_after, outside_scorer, run_table, summary
from .scaling_figures import head_spread_plot, km_plot, scaling_plot
from .sections import failures_section, holm_lines, note_lines
from .spec import Records, Rendered, Spec
from .stats import holm

__all__ = ["METRICS", "TESTS", "check", "render"]

RANDOM_CONTROL_LIMIT = 0.05  # a positive control that random actions pass more often than this proves nothing


def _episodes(specs, env: str, steps: dict) -> int:
    totals = {int(s.config["total_steps"]) // int(steps[env]) for s in specs if s.env == env}
    return max(totals) if totals else 0


def _fraction(specs) -> float:
    return float(specs[0].config["env"]["solved"]["fraction"]) if specs else survival.SOLVE_FRACTION


def _warmup(specs, env: str, steps: dict) -> int:
    return max((int(s.config["start_steps"]) // int(steps[env]) for s in specs if s.env == env), default=0)


def _checked_after(specs, env: str, steps: dict) -> int:
    return max((checked_after(s.config, int(steps[env])) for s in specs if s.env == env), default=0)


def _design(spec: Spec, specs, envs: list[str], variants: list[str]) -> list[str]:
    scale = spec.experiment.scale
    steps, base, fraction = scale.episode_steps, float(scale.random_success_base), _fraction(specs)
    seeds = len({s.seed for s in specs})
    after = any(_checked_after(specs, env, steps) for env in envs)
    checked = ("checked only at the episodes after the warm-up (the warm-up's episodes count in the fraction, but its "
               "luck cannot solve a run)" if after else "bsuite's rule, warm-up episodes included")
    lines = ["## Design", "", f"The task: {scale.env_about}.", "",
             f"A run is *solved* at the first training episode after which more than {fraction:.0%} of its episodes so far "
             f"found the reward ({checked}); a run never solved within its budget is censored "
             "there. Per scale, the budget in episodes, and what uniformly random actions (probability "
             f"{base:g}^{scale.name.split()[-1]} per episode) would achieve within it, in closed form:", "",
             f"| env | {scale.name} | episodes (warm-up of random actions) | random: P(one success at least) | random: P(solved) | "
             "random: P(solved within the warm-up) |", "|---|---|---|---|---|---|"]
    for env in envs:
        depth = float(scale["values"][env]) * math.log2(1 / base)
        e, w, a = _episodes(specs, env, steps), _warmup(specs, env, steps), _checked_after(specs, env, steps)
        lines.append(f"| {env} | {float(scale['values'][env]):g} | {e} ({w}) | {survival.random_agent_find_probability(depth, e):.3g} | "
                     f"{survival.random_agent_solve_probability(depth, e, fraction, a):.3g} | "
                     f"{survival.random_agent_solve_probability(depth, w, fraction, a):.3g} |")
    zero, half = survival.detectable_rate(seeds, seeds, 0.0), survival.detectable_rate(seeds, seeds, 0.5)
    lines += ["", "Every variant's warm-up is uniformly random actions, so a run solved within it was solved by chance, whatever the "
              "variant: the last column is that chance.", "", f"Variants: {', '.join(variants)}; {seeds} seeds each at every scale.", "",
              f"**Power.** With {seeds} runs a side, the one-sided Fisher test at alpha = {ALPHA} has 80% power only where the "
              f"better variant solves with probability {_rate(zero)} against 0 for the other, or {_rate(half)} against 0.5 "
              "(exact binomial power, `survival.fisher_power`); smaller differences will read *undecided*. Holm over the "
              "report's family asks more of each single test.", ""]
    return lines


def _budget_note(spec: Spec, specs, envs: list[str]) -> str:
    """What this budget's runs of the experiment are, in its own units (episodes), instead of the budget's general note."""
    steps = spec.experiment.scale.episode_steps
    episodes = sorted({_episodes(specs, env, steps) for env in envs})
    warmups = sorted({_warmup(specs, env, steps) for env in envs})
    per_env = {env: len({s.seed for s in specs if s.env == env}) for env in envs}
    seeds = str(max(per_env.values(), default=0))
    if len(set(per_env.values())) > 1:  # an env that `seeds_on` caps (a positive control with fewer runs)
        seeds += f" ({', '.join(f'{e}: {n}' for e, n in per_env.items() if n != max(per_env.values()))})"
    return (f"The `{spec.budget}` budget's runs of this experiment: {', '.join(map(str, episodes))} episodes a run at every "
            f"{spec.experiment.scale.name.split()[0]} ({', '.join(map(str, warmups))} of them a warm-up of random actions), {seeds} "
            "seeds per variant planned (the tables count the finished ones); a solved run may stop early. An undecided verdict "
            "means these runs cannot tell, not that there is no effect.")


def _rate(rate: float | None) -> str:
    return "1 (not even then: too few runs)" if rate is None else f"{rate:.2f} or more"


def _table(table: pd.DataFrame, outside) -> list[str]:
    label = str(outside["label"]) if outside else None
    lines = ["## Solved, per scale", ""]
    if outside:
        lines += [f"*{label}* (last column): {outside['about']}", ""]
    lines += ["| env | variant | solved | median episodes to solve (KM) | found the reward in training | greedy policy finds it "
              "at the end | mean final greedy return | stopped once solved |" + (f" {label} |" if label else ""),
              "|---|---|---|---|---|---|---|---|" + ("---|" if label else "")]
    for r in table.itertuples():
        median = f"{r.km_median:g}" if r.km_median is not None and not pd.isna(r.km_median) else f"not reached (> {r.budget:g})"
        extra = f" {r.outside:.2f} ({round(r.outside * r.n)} of {r.n}) |" if label else ""
        lines.append(f"| {r.env} | {r.variant} | {r.solved} of {r.n} | {median} | {r.found} of {r.n} | {r.greedy_found} of {r.n} "
                     f"| {r.final_return:.3f} | {r.stopped} |{extra}")
    return [*lines, ""]


def _random_chances(spec: Spec, specs, envs: list[str]) -> dict[str, float]:
    """env -> the closed-form chance that uniformly random actions are "solved" there within the budget, by the runs' rule."""
    scale = spec.experiment.scale
    steps, base, fraction = scale.episode_steps, float(scale.random_success_base), _fraction(specs)
    return {env: survival.random_agent_solve_probability(float(scale["values"][env]) * math.log2(1 / base), _episodes(specs, env, steps),
                                                          fraction, _checked_after(specs, env, steps)) for env in envs}


def _control(table: pd.DataFrame, chance: dict[str, float]) -> str:
    """The positive control, the easiest scale: every variant must solve at least half its runs there, and random actions
    must not (their closed-form chance printed on the same line; above RANDOM_CONTROL_LIMIT the control proves nothing)."""
    if not len(table):
        return "No run is counted yet."
    first = table[table.scale == table.scale.min()]
    where = f"{first.env.iloc[0]}"
    p = chance.get(where, float("nan"))
    counts = ", ".join(f"{r.variant} {r.solved} of {r.n}" for r in first.itertuples())
    odds = (f"random actions would pass it with probability {p:.2g} (closed form, `survival.random_agent_solve_probability`, "
            "by the runs' own solved rule)")
    if p > RANDOM_CONTROL_LIMIT:
        odds += f", above {RANDOM_CONTROL_LIMIT}: passing it does not tell learning from chance"
    failed = [r.variant for r in first.itertuples() if r.fraction < 0.5]
    if failed:
        return (f"**The positive control failed**: at {where}, the easiest scale ({odds}), {', '.join(failed)} solved in fewer than half "
                f"of their runs ({counts}), so this pipeline cannot tell exploration from not learning there.")
    return f"The positive control held: at {where}, the easiest scale ({odds}), every variant solved in at least half of its runs ({counts})."


def _primary(exp, table: pd.DataFrame, family: dict, adjusted: dict) -> list[str]:
    """The test the experiment named before its runs (`primary`: claim, env, metric, alternative {a, b}), its power at the
    runs counted, and its verdict, before and after Holm."""
    primary = exp.get("primary")
    if not primary:
        return []
    claim = next((c for c in exp.get("claims") or [] if str(c["id"]) == str(primary["claim"])), None)
    if claim is None:
        return []
    key = f"{primary['claim']} {primary['env']} {primary['metric']}"
    here = table[table.env == primary["env"]]
    n = {side: int(here[here.variant == claim[side]].n.sum()) for side in ("a", "b")}
    alt = primary["alternative"]
    power = survival.fisher_power(n["a"], n["b"], float(alt["a"]), float(alt["b"]), ALPHA) if min(n.values()) else float("nan")
    planned = _planned_power(exp, alt)
    line = (f"**Primary test** (named in the experiment's yaml before its runs): claim ({primary['claim']}) at {primary['env']}, "
            f"{primary['metric'].replace('_', ' ')}, by the one-sided Fisher exact test; the other tests are secondary, and Holm runs over "
            f"the report's whole family. Its power against {claim['b']} solving {float(alt['b']):g} and {claim['a']} solving "
            f"{float(alt['a']):g}: {planned} as designed; {'n/a' if math.isnan(power) else format(power, '.2f')} at the {n['a']} v {n['b']} runs counted (exact, "
            f"`survival.fisher_power`, alpha {ALPHA}, before Holm).")
    if key in family:
        line += f" Result: p = {family[key]:.3g}, Holm-adjusted {adjusted[key]:.3g}."
    else:
        line += " Result: not yet (no counted runs of both sides there)."
    return [line, ""]


def _planned_power(exp, alt) -> str:
    seeds = exp.get("seeds")
    return f"{survival.fisher_power(int(seeds), int(seeds), float(alt['a']), float(alt['b']), ALPHA):.2f} at {seeds} v {seeds}" if seeds else "n/a"


def _conclusion(control: str, table: pd.DataFrame, claims, family: dict, adjusted: dict) -> list[str]:
    lines = ["**What to conclude.** " + control]
    for claim in claims:
        keys = [k for k in family if k.split(" ", 1)[0] == str(claim["id"])]
        held = [k for k in keys if adjusted[k] <= ALPHA]
        fractions = "; ".join(f"{r.env} {r.solved}/{r.n}" for r in table[table.variant == claim["a"]].itertuples())
        others = "; ".join(f"{r.env} {r.solved}/{r.n}" for r in table[table.variant == claim["b"]].itertuples())
        verdict = (f"supported by {len(held)} of its {len(keys)} tests after Holm ({', '.join(k.split(' ', 1)[1] for k in held)})"
                   if held else f"not supported: none of its {len(keys)} tests survives Holm" if keys else "not run (no counted runs of both sides)")
        lines.append(f"({claim['id']}) {claim['text']}: {verdict}. {claim['a']} solved {fractions or 'nothing counted'}; "
                     f"{claim['b']} {others or 'nothing counted'}.")
    return [" ".join(lines), ""]


def _cost(table: pd.DataFrame, runs: pd.DataFrame) -> list[str]:
    if not len(runs):
        return []
    per = table.groupby("variant", sort=False).wall_time_s.sum() / 60
    return ["## Cost", "", f"{len(runs)} counted runs, {runs.wall_time_s.sum() / 3600:.2f} core-hours of training in all "
            f"(meta.json's wall time, one torch thread a run): " + "; ".join(f"{v} {m:.1f} min" for v, m in per.items()) + ".", ""]


def render(records: Records, spec: Spec) -> Rendered:
    exp, specs, stem = spec.experiment, records.specs[spec.name], spec.output
    _, trials = records.frames[spec.name]
    variants = list(dict.fromkeys(s.variant for s in specs))
    envs = list(dict.fromkeys(s.env for s in specs))
    scales = {e: float(exp.scale["values"][e]) for e in envs}
    runs, trials = run_table(trials, scales, {e: int(exp.scale.episode_steps[e]) for e in envs}, outside_scorer(exp))
    table = summary(runs, variants, envs)
    claims = list(exp.get("claims") or [])
    claim_lines, family = decide(claims, TESTS, runs)
    adjusted = holm(family) if family else {}
    control = _control(table, _random_chances(spec, specs, envs))
    parts = [header.block(spec.title, spec.budget, _budget_note(spec, specs, envs), records.context, trials, note_lines(exp.get("notes"), trials),
                          targets=spec.targets), *_conclusion(control, table, claims, family, adjusted)]
    parts += _primary(exp, table, family, adjusted)
    parts += _design(spec, specs, envs, variants) + _table(table, exp.get("outside_score"))
    labels = {e: f"{exp.scale.name} = {scales[e]:g}" for e in envs}
    files = {f"figures/{stem}_scaling.png": scaling_plot(runs, table, variants, exp.scale.name, float(exp.scale.random_success_base), spec.title),
             f"figures/{stem}_km.png": km_plot(runs, variants, envs, labels)}
    parts += ["## Episodes to solve against the scale", "", f"![scaling](figures/{stem}_scaling.png)", "",
              "## Kaplan-Meier curves", "", "The fraction of each variant's runs not yet solved after t episodes, per scale.", "",
              f"![Kaplan-Meier](figures/{stem}_km.png)", ""]
    if table.head_spread.notna().any() if len(table) else False:
        files[f"figures/{stem}_head_spread.png"] = head_spread_plot(table, variants, exp.scale.name)
        parts += ["## Head spread", "", "How far apart the heads act (the mean pairwise L2 distance of the N heads' actions on each "
                  "training minibatch, averaged over training and runs): Thompson sampling explores only as far as the heads "
                  "disagree.", "", f"![head spread](figures/{stem}_head_spread.png)", ""]
    parts += ["## Claims", "", "One-sided tests in each claim's direction: *supported* when p < 0.05, *contradicted* when the reverse "
              "one-sided test gives p < 0.05, else *undecided*.", "", *claim_lines,
              *holm_lines(family, "this report tests (one-sided, claimed direction)"), ""]
    parts += _cost(table, runs) + [failures_section(trials)]
    return Rendered("\n".join(parts).rstrip() + "\n", files)


def check(spec: Spec) -> None:
    """Before any work: every env of the experiment has a scale value and an episode length, and the base is in (0, 1)."""
    from algorithms.config import ConfigError

    exp = spec.experiment
    where = f"{experiment.where(spec.name)}: scale"
    scale = exp.get("scale")
    if scale is None:
        raise ConfigError(f"{where}: missing; a scaling report needs scale.name, .values, .episode_steps and .random_success_base")
    for env in exp.envs:
        for key in ("values", "episode_steps"):
            if env not in (scale.get(key) or {}):
                raise ConfigError(f"{where}.{key}.{env}: missing; every env of the experiment needs one")
    base = scale.get("random_success_base")
    if not isinstance(base, (int, float)) or not 0 < base < 1:
        raise ConfigError(f"{where}.random_success_base={base!r}: allowed is a number between 0 and 1")
