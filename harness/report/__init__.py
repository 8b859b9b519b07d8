"""Reports recomputed from run directories only: `reports/fig2.md`, `fig3.md`, `table1.md` and their figures.

Nothing here trains: every number is read from `<out>/runs/...` (evaluations.csv, meta.json, profile.json),
so a report can be regenerated at any time with `python -m harness reproduce <target> --report-only`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from algorithms.notes import RECONSTRUCTION_NOTE

from ..io import atomic_write_text
from ..runner import TrialSpec, load_experiment
from .stats import bootstrap_ci, iqm
from .text import fmt, write

LAST_K = 5  # Fig. 3 metric: mean of the last five evaluations


NOT_COUNTED = ("not counted", "altered")  # trial statuses of runs that say finished but are not counted (see harness.records)


def load_trials(specs: list[TrialSpec]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(curves: one row per evaluation, trials: one row per trial with status, final return, provenance). Each run is read
    once (`harness.records.load_record`, checked against its trial's config) and kept in the `record` column; a run that says
    finished but fails a check has status `not counted` (`altered`: a file differs from its manifest) and its problem as
    `error`, so it is listed, never counted. `algo`, `n_heads` and `beta` come from a counted run's config.yaml (the
    trial's config for any other): reports read N and beta there, not from the variant's label."""
    from ..records import ALTERED, derived, load_record

    curves, trials = [], []
    for s in specs:
        rec = load_record(s.run_dir, s.config)
        meta = rec.meta or {}
        status = rec.status if not rec.flagged else ALTERED if rec.status == ALTERED else NOT_COUNTED[0]
        error = rec.problem if rec.flagged or rec.meta is None and rec.problems else meta.get("error")
        fields = derived(rec.config if rec.counted else s.config)  # a run not counted: the trial's planned values
        row = {"experiment": s.experiment, "env": s.env, "variant": s.variant, "seed": s.seed, "status": status,
               "error": error, "wall_time_s": meta.get("wall_time_s", np.nan), "commit": meta.get("commit"),
               "diverged": meta.get("diverged"), "copied_from": meta.get("copied_from"),
               "final_return": np.nan, "last5_return": np.nan, "run_dir": str(s.run_dir),
               "algo": fields["algo"], "n_heads": fields["n_heads"], "beta": fields["beta"], "record": rec}
        ev = rec.evaluations if status == "finished" else None
        if ev is not None and len(ev):
            row["final_return"] = float(ev["mean_return"].iloc[-1])
            row["last5_return"] = float(ev["mean_return"].iloc[-LAST_K:].mean())
            curves.append(ev.assign(env=s.env, variant=s.variant, seed=s.seed))
        trials.append(row)
    curve_df = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame(columns=["step", "mean_return", "std_return", "env", "variant", "seed"])
    columns = ["experiment", "env", "variant", "seed", "status", "error", "wall_time_s", "commit", "diverged", "copied_from", "final_return",
               "last5_return", "run_dir", "algo", "n_heads", "beta", "record"]
    return curve_df, pd.DataFrame(trials, columns=columns)  # no trials: still every column, so a report over none renders


def summarise(trials: pd.DataFrame, value: str = "final_return") -> pd.DataFrame:
    """Per (env, variant): trials finished/failed, mean, 95% bootstrap CI, IQM and best of `value`."""
    rows = []
    for (env, variant), g in trials.groupby(["env", "variant"], sort=False):
        v = g.loc[g.status == "finished", value].dropna().to_numpy()
        lo, hi = bootstrap_ci(v)
        rows.append({"env": env, "variant": variant, "finished": len(v), "failed": int((g.status == "failed").sum()),
                     "mean": float(v.mean()) if len(v) else np.nan, "ci_low": lo, "ci_high": hi,
                     "iqm": iqm(v), "best": float(v.max()) if len(v) else np.nan})
    return pd.DataFrame(rows)


# --- provenance -------------------------------------------------------------------------------------
def _wall_time_line(run_info: dict) -> str:
    command = run_info.get("command", "python -m harness reproduce")
    wall = run_info.get("wall_time_s")
    if wall is None or not np.isfinite(wall):  # --report-only: nothing ran, so no command time to claim
        return f"- wall time of the command: n/a, re-rendered from existing runs (`{command}`)"
    return f"- wall time of the command: {wall / 60:.1f} min (`{command}`)"


def _history_lines(run_info: dict, targets: tuple[str, ...], trials: pd.DataFrame | None = None) -> list[str]:
    """The training commands (from `<out>/reproduce.json`) that made this report's runs, each with its wall time and, when it
    did not finish, how it ended; then the sittings that file lost, reconstructed from the runs' own meta.json
    (`harness/report/sittings.py`), marked as such."""
    from ..rundir import pid_alive
    from . import sittings

    made_nothing = lambda h: h.get("trials_trained") == 0 and h.get("profiles_made") == 0  # both recorded, both zero
    rows = [h for h in run_info.get("history") or [] if h.get("target") in targets and not made_nothing(h)]
    runs = []
    if trials is not None and "record" in trials:
        runs = [{**(r.record.meta or {}), "trial_id": r.run_dir} for r in trials.itertuples() if r.status == "finished" and r.record is not None]
    lost = sittings.lines(runs, rows) if runs else []
    if not rows and not lost:
        return []
    lines = ["- the commands that trained these runs (from `reproduce.json`; wall time of each, on the machine that ran it):"]
    for h in rows:
        status = h.get("status", "finished")
        if status == "running" and not pid_alive(h.get("pid"), h.get("started")):
            status = "interrupted"  # its process is gone: it ended without saying so (SIGKILL, a machine's end)
        when = f", finished {h['finished'].replace('T', ' ').rstrip('Z')} UTC" if h.get("finished") else ""
        if status != "finished":
            when = f", {status} (wall time as last recorded)"
        trained = f", {h['trials_trained']} trials trained" if h.get("trials_trained") else ""
        trained += f", {h['profiles_made']} profiles" if h.get("profiles_made") else ""
        wall = f"{h['wall_time_s'] / 60:.1f} min" if h.get("wall_time_s") is not None else "wall time unknown"
        lines.append(f"  - `{h['command']}`: {wall}, {h.get('jobs') or '?'} parallel{trained}{when}")
    return lines + lost


def _counted(values: list[str]) -> str:
    """'a' when every run agrees, else 'a (3 runs) or b (2 runs)', the most common first."""
    counts = Counter(values).most_common()
    return counts[0][0] if len(counts) == 1 else " or ".join(f"{v} ({n} run{'s' * (n != 1)})" for v, n in counts)


def _environment_lines(metas: list[dict], run_info: dict, concurrency: str | None) -> list[str]:
    """The versions and CPU the runs recorded (meta.json, profile.json), and, where they differ, the ones this report was rendered
    with: a report re-rendered elsewhere or later must not pass the renderer's machine off as the runs'."""
    from .. import provenance

    here = {k: v for k, v in provenance.versions().items() if v != "not installed"}
    cpu = provenance.cpu_model()
    runs_versions = [m["versions"] for m in metas if isinstance(m.get("versions"), dict)]
    runs_cpus = [str(m["machine"]["host_cpu"]) for m in metas if isinstance(m.get("machine"), dict) and "host_cpu" in m["machine"]]
    names = list(here) + sorted({k for v in runs_versions for k in v} - set(here))
    ran = {k: [str(v[k]) for v in runs_versions if v.get(k, "not installed") != "not installed"] for k in names}
    same = all(set(ran[k]) <= {here.get(k)} for k in names) and set(runs_cpus) <= {cpu}
    cores = provenance.machine("cpu")["cores"]
    how = f"device `{run_info.get('device', 'cpu')}`, {concurrency or str(run_info.get('jobs', '?')) + ' parallel trials'}, 1 torch thread each"
    if same:  # the runs recorded what this machine has (or recorded nothing): one line each, as always
        return [f"- versions: {', '.join(f'{k} {v}' for k, v in here.items())}", f"- machine: {cpu}, {cores} cores; {how}"]
    shown = ", ".join(f"{k} {_counted(ran[k])}" for k in names if ran[k])
    differs = ", ".join(f"{k} {v}" for k, v in here.items() if set(ran.get(k) or []) != {v} and ran.get(k)) or "the same versions"
    return [f"- versions of the runs (as they recorded them): {shown}",
            f"- machine of the runs: {_counted(runs_cpus) if runs_cpus else 'not recorded'}; {how}",
            f"- this report was rendered with {differs}, on {cpu} ({cores} cores)"]


def _dbddpg_note(specs: list[TrialSpec]) -> list[str]:
    """The reconstruction note, where a report has DBDDPG trials (the long budget's have none)."""
    return [f"- DBDDPG: {RECONSTRUCTION_NOTE}"] if any((s.config.get("algo") or {}).get("name") == "dbddpg" for s in specs) else []


def provenance_block(title: str, budget: str, trials: pd.DataFrame | None, run_info: dict, extra: list[str] = (), unit: str = "trials",
                     commits: list[str] | None = None, concurrency: str | None = None, budget_note: str | None = None,
                     targets: tuple[str, ...] = (), metas: list[dict] | None = None) -> str:
    """`commits`: the runs' commits when they are not trials' (Table 1's profiles); `concurrency`: how the runs
    shared the machine, when not `run_info['jobs']` parallel trials (Table 1 profiles one at a time); `metas`: what the
    runs recorded of their versions and machine, when they are not trials' meta.json (Table 1's profile.json)."""
    from .. import provenance

    if commits is None and trials is not None and len(trials) and "record" in trials:  # every attempt's commit (rundir.run_commits)
        from ..rundir import run_commits

        commits = [c for r in trials.itertuples() for c in (run_commits(r.record.meta) if r.record is not None else [r.commit])]
    elif commits is None:
        commits = trials.commit.dropna() if trials is not None and len(trials) else []
    commits = sorted({c for c in commits if c})
    if metas is None:
        metas = [r.record.meta for r in trials.itertuples() if r.record is not None and isinstance(r.record.meta, dict)] \
            if trials is not None and len(trials) and "record" in trials else []
    lines = [f"# {title}", "",
             f"**Budget: `{budget}`.** " + (BUDGET_NOTE.get(budget, "") if budget_note is None else budget_note), ""]
    if trials is not None and len(trials):
        n_fin, n_fail = int((trials.status == "finished").sum()), int((trials.status == "failed").sum())
        n_out = int(trials.status.isin(NOT_COUNTED).sum())  # say finished, fail a check: listed under "Runs not counted"
        lines.append(f"- {unit}: {len(trials)} ({n_fin} finished, {n_fail} failed, {len(trials) - n_fin - n_fail - n_out} missing"
                     + (f", {n_out} not counted: see \"Runs not counted\"" if n_out else "") + ")")
        copied = trials.copied_from.notna() if "copied_from" in trials else pd.Series(False, index=trials.index)
        note = (f"; {int(copied.sum())} finished trials are copies of an identical run (same config and seed, `copied_from` in"
                " their meta.json), trained once and not counted again") if copied.any() else ""
        lines.append(f"- training wall time: {trials.wall_time_s[~copied].sum() / 3600:.2f} h summed over {unit}{note}")
    lines += [f"- commit(s) of the runs: {', '.join(f'`{c}`' for c in commits) or 'n/a'}",
              f"- report generated by commit `{provenance.git_commit()}`",
              *_environment_lines(metas, run_info, concurrency),
              _wall_time_line(run_info), *_history_lines(run_info, targets, trials),
              *extra, ""]
    return "\n".join(lines)


BUDGET_NOTE = {
    "smoke": "Seconds of training, for tests only: these numbers are not evidence of anything.",
    "ci": "Minutes of training, to exercise the code: these numbers are not evidence about the paper's claims.",
    "reduced": "A reduced budget (a few percent of the paper's 1M steps, few trials): early-training evidence only, "
               "NOT paper-scale evidence. Read the curves as a check that the harness runs, not as a verdict.",
    "evidence": "The evidence budget: 25,000 steps (2.5% of the paper's 1M; 10% warm-up), 5 seeds per algorithm, 5 evaluation "
                "episodes, fewer envs than the paper (each report names its own). Verdicts here are about early learning (the first 25k steps), NOT about "
                "the paper's 1M-step results; an undecided verdict means these runs cannot tell, not that there is no effect.",
    "long": "The long budget: HalfCheetah only, 100,000 steps (10% of the paper's 1M; 10,000 random warm-up steps), 5 seeds "
            "per variant, an evaluation every 5,000 steps over 5 episodes. Verdicts here are about the first 100k steps, NOT about "
            "the paper's 1M-step results; an undecided verdict means these runs cannot tell, not that there is no effect.",
    "paper": "The paper's scale (1M steps, 4 trials, evaluation every 5,000 steps over 10 episodes).",
}


_fmt = fmt  # one number format for every report (harness/report/text.py)


def summary_table(summary: pd.DataFrame, value_name: str) -> str:
    lines = [f"| env | variant | finished / failed | mean {value_name} | 95% CI | IQM | best trial |", "|---|---|---|---|---|---|---|"]
    for r in summary.itertuples():
        lines.append(f"| {r.env} | {r.variant} | {r.finished} / {r.failed} | {_fmt(r.mean)} | [{_fmt(r.ci_low)}, {_fmt(r.ci_high)}] "
                     f"| {_fmt(r.iqm)} | {_fmt(r.best)} |")
    return "\n".join(lines)


def failures_section(trials: pd.DataFrame) -> str:
    """The trials not counted: failed or missing ones, then (their own section) runs that say finished but fail a check of
    `harness.records`, each with its one-line problem."""
    flagged = trials.status.isin(NOT_COUNTED)
    bad, out = trials[(trials.status != "finished") & ~flagged], trials[flagged]
    lines = []
    if not bad.empty:
        lines += ["## Failed or missing trials", "", "| trial | status | error |", "|---|---|---|"]
        for r in bad.itertuples():
            lines.append(f"| `{r.run_dir}` | {r.status} | {str(r.error or '').replace('|', '/')[:200]} |")
    if not out.empty:
        lines += ["" if lines else None, "## Runs not counted", "",
                  "These runs say they finished, but a file does not hold what a finished run of this trial writes (or no longer "
                  "matches the sha256 its run recorded): no number above comes from them.", "",
                  "| trial | status | problem |", "|---|---|---|"]
        for r in out.itertuples():
            lines.append(f"| `{r.run_dir}` | {r.status} | {str(r.error or '').replace('|', '/')[:300]} |")
    return "\n".join(x for x in lines if x is not None) + "\n" if lines else ""


# --- claims -------------------------------------------------------------------------------------------
def compare(summary: pd.DataFrame, env: str, a: str, b: str, budget: str) -> str:
    """One line: which of a and b is higher here, whether the 95% CIs separate, and what that supports."""
    ra, rb = summary[(summary.env == env) & (summary.variant == a)], summary[(summary.env == env) & (summary.variant == b)]
    if ra.empty or rb.empty or not (np.isfinite(ra["mean"].iloc[0]) and np.isfinite(rb["mean"].iloc[0])):
        return f"{a} vs {b}: no finished trials to compare."
    ra, rb = ra.iloc[0], rb.iloc[0]
    higher = a if ra["mean"] > rb["mean"] else b
    separated = np.isfinite(ra.ci_low) and np.isfinite(rb.ci_low) and (ra.ci_low > rb.ci_high or rb.ci_low > ra.ci_high)
    n = int(min(ra.finished, rb.finished))
    if n < 2:
        verdict = "with one trial there is no interval, so this run cannot tell them apart"
    else:
        verdict = "the 95% CIs are disjoint" if separated else "the 95% CIs overlap, so this run cannot tell them apart"
    scope = "" if budget == "paper" and n >= 4 else f" With {n} trial(s) per algorithm at the `{budget}` budget this is not evidence about the paper's 1M-step claim."
    return f"{a} {_fmt(ra['mean'])} vs {b} {_fmt(rb['mean'])}: {higher} is higher; {verdict}.{scope}"


def _variant(summary: pd.DataFrame, prefix: str) -> str | None:
    names = [v for v in summary.variant.unique() if v.startswith(prefix)]
    return names[0] if names else None


def fig2_report(specs: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    from . import evidence, figures

    curves, trials = load_trials(specs)
    summary = summarise(trials)
    envs = list(dict.fromkeys(s.env for s in specs))
    variants = list(dict.fromkeys(s.variant for s in specs))
    refs = {f"RL Zoo {algo}, 1M steps (1 run)": by_env for algo, by_env in evidence.RL_ZOO.items()}
    fig = figures.curves(curves, envs, out / "figures" / "fig2.png",
                         "Fig. 2: evaluation return (mean, 95% bootstrap CI; dashed: best trial; dotted: RL Zoo at 1M steps)", refs)
    cfg0 = specs[0].config if specs else {}
    extra = _dbddpg_note(specs) + _dbddpg_rules(trials)
    if cfg0:
        extra.append(f"- per trial: {cfg0['total_steps']:,} steps ({cfg0['start_steps']:,} random warm-up), evaluation every "
                     f"{cfg0['eval_every']:,} steps over {cfg0['eval_episodes']} seeded greedy episodes, precision {cfg0['precision']}")
    extra += _outside_notes(trials)
    parts = [provenance_block("Fig. 2: return over training (DDPG, TD3, DBDDPG, Multi-TD3)", budget, trials, run_info, extra,
                              targets=("fig2", "all")),
             "Solid lines: mean over trials with a 95% bootstrap CI band (the honest view). Dashed lines: the best trial, "
             "which is what the paper plots (\"the best trials are compared in Fig. 2\"). Dotted: RL Zoo's published TD3 and DDPG "
             "returns after 1M steps (one run each, gym's `pybullet_envs` v0 tasks), for scale.", "",
             f"![Fig. 2]({fig.relative_to(out)})", "",
             "## Final return (last evaluation)", "", summary_table(summary, "final return"), ""]
    scores = evidence.run_scores(curves, trials)
    if len(scores):
        learn_lines, learned = evidence.learning_table(scores)
        parts += ["## Has learning happened?", "",
                  f"Each run's score is the mean of its last {evidence.FINAL_EVALS} evaluations; its step-0 return is that of the "
                  "untrained policy. Gain: score minus step-0 return, per run, with a 95% bootstrap CI over runs.", "",
                  *learn_lines, ""]
        parts += _statistics_section(scores, variants, out)
        parts += _claims_section(scores, variants, envs, learned, budget)
    if _separation_on(budget):
        from . import separation

        mt, td3, ddpg = (_first(variants, p) for p in ("Multi-TD3", "TD3", "DDPG"))
        parts += separation.section(curves, [("(1) Multi-TD3 beats TD3", mt, td3), ("(2) TD3 beats DDPG", td3, ddpg)], envs, out, "fig2")
    parts.append(_diverged_section(trials))
    parts.append(failures_section(trials))
    return _write(out / "fig2.md", parts)


def _dbddpg_rules(trials: pd.DataFrame) -> list[str]:
    """Which confidence rule the DBDDPG runs on disk used (runs made before the rule was a config key used `absolute`):
    read from each run's config.yaml, as `load_trials` read it."""
    rules = {}
    for r in trials.itertuples():
        stored = r.record.config
        if stored is None or r.algo != "dbddpg":
            continue
        rules.setdefault(stored["algo"].get("confidence_rule", "absolute (the earlier rule, softmax(-e / T))"), []).append(r.run_dir)
    return [f"- DBDDPG runs here use confidence_rule={rule} ({len(ids)} runs)" for rule, ids in rules.items()]


def _outside_notes(trials: pd.DataFrame) -> list[str]:
    if "algo" in trials and (trials.algo == "sb3_td3").any():
        return ["- SB3 TD3: Stable-Baselines3's TD3 with our set B where SB3 allows (harness/conf/algo/sb3_td3.yaml), at the same "
                "steps, seeds and evaluation protocol: an outside reference for our TD3 (a lockstep test shows the two updates agree "
                "to float32 rounding from the same weights and batches, so a difference in the curves lies in the loop, not the update)"]
    return []


def _statistics_section(scores: pd.DataFrame, variants: list[str], out: Path) -> list[str]:
    from . import evidence, figures, stats

    norm = evidence.normalised(scores)
    csv_path = out / "fig2_scores.csv"  # the numbers every statistic below rests on, in the cross-check's format
    atomic_write_text(csv_path, norm.rename(columns={"variant": "algorithm", "env": "task", "seed": "run", "score": "raw_score"})
                      .assign(score=norm.norm)[["algorithm", "task", "run", "score", "raw_score", "step0", "final_step"]]
                      .to_csv(index=False))
    parts = ["## Statistics (Agarwal et al. 2021)", "", evidence.NORMALISATION_NOTE,
             f"IQM: interquartile mean of the normalised scores, with a 95% stratified bootstrap CI ({evidence.REPS} samples; runs "
             "resampled within each env). The same definitions as the `rliable` package, checked against it by `nox -s crosscheck`; "
             f"the scores are in `{csv_path.name}` (`nox -s crosscheck -- {csv_path}` checks these very numbers).", "",
             *evidence.iqm_table(norm, variants), ""]
    everywhere = [v for v in variants if evidence.envs_of(norm, v) == list(dict.fromkeys(norm.env))]
    mats = {v: evidence.score_matrix(norm, v, list(dict.fromkeys(norm.env))) for v in everywhere}
    mats = {v: m for v, m in mats.items() if m is not None and len(m) >= 2}
    if mats:
        profiles = stats.performance_profile(mats, reps=evidence.REPS, seed=0)
        fig = figures.performance_profiles(profiles, out / "figures" / "fig2_profiles.png",
                                           f"Performance profiles over {', '.join(dict.fromkeys(norm.env))}")
        parts += [f"![performance profiles]({fig.relative_to(out)})", "",
                  "Performance profile: the fraction of runs (over every env) whose normalised score exceeds tau, with 95% "
                  "stratified bootstrap bands; variants that ran on every env only.", ""]
    return parts


EXACT_RULE = ("decided by an exact two-sided rank test at alpha = 0.05 (`harness/report/evidence.py`): on one env, Mann-Whitney U "
              "of X's runs against Y's; over several envs, the sum of the per-env U with runs permuted within each env, its null "
              "distribution counted exactly (no sampling). **Supported** when p <= 0.05 and P(X > Y) > 0.5, **contradicted** when "
              "p <= 0.05 and P(X > Y) < 0.5, **undecided** otherwise. P(X > Y), the probability that a run of X scores higher than a "
              "run of Y, with its 95% stratified bootstrap CI, is the effect size beside it (rliable's definition); it plays no part "
              "in the verdict, so no bootstrap seed can move one.")


def _exact_text(c, x: str, y: str) -> str:
    """'p = 0.019 (U = 3.0, 5 v 5 runs), P(x > y) = 0.18 [0.00, 0.40]' for an `evidence.ExactClaim`."""
    return f"p = {c.pvalue:.3g} (U = {c.statistic:g}, {c.runs[0]} v {c.runs[1]} runs), P({x} > {y}) = {_poi_text(c.poi)}"


def holm_lines(decided: dict[str, float], what: str) -> list[str]:
    """The Holm-Bonferroni adjustment over the claims a report decides by a p-value (`decided`: claim -> p), and which of
    its verdicts survive it at alpha = 0.05."""
    from . import stats

    if not decided:
        return []
    adjusted = stats.holm(decided)
    cells = "; ".join(f"{k}: p = {decided[k]:.3g}, Holm {adjusted[k]:.3g} ({'survives' if adjusted[k] <= stats.ALPHA else 'does not survive'})"
                      for k in decided)
    kept = [k for k in decided if adjusted[k] <= stats.ALPHA]
    claims = "the 1 claim" if len(decided) == 1 else f"the {len(decided)} claims"  # one claim: Holm is its own p
    return [f"- **Holm over {claims} {what}** (family-wise error rate <= 0.05): {cells}. "
            + (f"Significant after the correction: {', '.join(kept)}." if kept else "None is significant after the correction.")]


def _claims_section(scores: pd.DataFrame, variants: list[str], envs: list[str], learned: dict, budget: str) -> list[str]:
    from . import evidence

    norm = evidence.normalised(scores)
    mt, td3, ddpg, db = (_first(variants, p) for p in ("Multi-TD3", "TD3", "DDPG", "DBDDPG"))
    sb3 = _first(variants, "SB3")
    lines = ["## Claims check", "",
             f"One line per claim of the paper, on the normalised scores, over the envs both variants ran on, {EXACT_RULE}", ""]
    if td3:
        not_learned = [e for e in envs if not learned.get((e, td3), False)]
        lines.append(f"- Precondition, TD3 has learned on every env: {'yes' if not not_learned else 'NO on ' + ', '.join(not_learned)} "
                     "(the gain's 95% CI above 0, table above). " + ("" if not not_learned else "Verdicts on those envs say little."))
    decided: dict[str, float] = {}

    def claim(title: str, x: str | None, y: str | None) -> None:
        if not (x and y):
            lines.append(f"- {title}: undecided (not run at this budget)")
            return
        on = evidence.envs_of(norm, x, y)
        if not on:
            lines.append(f"- {title}: undecided (no finished runs of both yet)")
            return
        c = evidence.claim_exact(norm, x, y, on)
        if c is None:  # runs on every env, but no seed that every env has: nothing to pair within envs
            lines.append(f"- {title}: undecided (no seed of both finished on every one of {', '.join(on)})")
            return
        decided[title.split(" ")[0]] = c.pvalue
        per_env = "; ".join(f"{e}: {_exact_text(evidence.claim_exact(norm, x, y, [e]), x, y)}" for e in on) if len(on) > 1 else ""
        missing = [e for e in envs if e not in on]
        scope = f"; on {', '.join(on)} only, {', '.join(missing)} not run (or not finished) for both" if missing else ""
        pooled = "Pooled over " + ", ".join(on) + " (within-env permutations)" if len(on) > 1 else "On " + on[0]
        lines.append(f"- {title}: **{c.verdict}**{scope}. {pooled}: {_exact_text(c, x, y)}" + (f"; per env: {per_env}" if per_env else ""))

    claim("(1) Multi-TD3 beats TD3", mt, td3)
    claim("(2) TD3 beats DDPG", td3, ddpg)
    claim("(3a) Multi-TD3 beats DBDDPG", mt, db)
    if mt and td3 and db and ddpg:
        on = evidence.envs_of(norm, mt, td3, db, ddpg)
        g = evidence.gain_difference(norm, mt, td3, db, ddpg, on, reps=evidence.GAIN_REPS) if on else None
        if g is None:
            lines.append(f"- (3b) Multi-TD3 gains more over TD3 than DBDDPG over DDPG: undecided (fewer than {evidence.MIN_RUNS} runs per algorithm)")
        else:
            lines.append(f"- (3b) Multi-TD3 gains more over TD3 than DBDDPG over DDPG: **{evidence.verdict_interval(g[1], g[2])}** "
                         f"(a difference of gains has no rank test: decided by its 95% stratified bootstrap CI, {evidence.GAIN_REPS:,} "
                         f"samples, supported above 0, contradicted below; not in the Holm family). "
                         f"(IQM(Multi-TD3) - IQM(TD3)) - (IQM(DBDDPG) - IQM(DDPG)) = {g[0]:+.3f} [95% CI {g[1]:+.3f}, {g[2]:+.3f}] in "
                         f"normalised score, over {', '.join(on)}")
    else:
        lines.append("- (3b) Multi-TD3 gains more over TD3 than DBDDPG over DDPG: undecided (not run at this budget)")
    lines.append("- (4) return grows with N, (5) beta has an interior optimum: fig3.md; (6) the runtime order of Table 1: table1.md")
    lines += holm_lines(decided, "this report tests exactly")
    if sb3 and td3 and not evidence.envs_of(norm, td3, sb3):
        lines.append("- Outside reference (our TD3 against SB3's TD3): not run yet")
    elif sb3 and td3:
        on = evidence.envs_of(norm, td3, sb3)
        c = evidence.claim_exact(norm, td3, sb3, on)
        meaning = {"supported": "our TD3 scores higher", "contradicted": "SB3's TD3 scores higher",
                   "undecided": "no difference detected at this budget"}[c.verdict] if c is not None else None
        if c is None:
            lines.append(f"- Outside reference, our TD3 against SB3's TD3: undecided (no seed of both finished on every one of {', '.join(on)})")
        else:
            lines.append(f"- Outside reference, our TD3 against SB3's TD3 (not a claim of the paper; outside the Holm family) on "
                         f"{', '.join(on)}: {meaning}; {_exact_text(c, 'ours', 'SB3')}")
    scope = BUDGET_NOTE.get(budget, "")
    lines += ["", f"Budget `{budget}`: {scope}" if scope else "", ""]
    return lines


def _first(variants: list[str], prefix: str) -> str | None:
    return next((v for v in variants if v.startswith(prefix)), None)


def _poi_text(iv) -> str:
    from .evidence import MIN_RUNS

    if iv is None:
        return "n/a"
    if not np.isfinite(iv.low):
        return f"{iv.point:.2f} (no CI: fewer than {MIN_RUNS} runs)"
    return f"{iv.point:.2f} [{iv.low:.2f}, {iv.high:.2f}]"


def _diverged_section(trials: pd.DataFrame) -> str:
    from ..rundir import DIVERGENCE_RULE

    bad = [r for r in trials.itertuples() if isinstance(getattr(r, "diverged", None), dict)]
    if not bad:
        return f"No run was flagged as diverged ({DIVERGENCE_RULE})\n"
    lines = ["## Diverged runs", "", DIVERGENCE_RULE, "", "| trial | step | q_mean | bound |", "|---|---|---|---|"]
    for r in bad:
        lines.append(f"| `{r.run_dir}` | {r.diverged['step']} | {r.diverged['q_mean']:.3g} | {r.diverged['bound']:.3g} |")
    return "\n".join(lines) + "\n"


def fig3_report(specs_n: list[TrialSpec], specs_beta: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    from . import figures

    parts = []
    curves_n, trials_n = load_trials(specs_n)
    curves_b, trials_b = load_trials(specs_beta)
    all_trials = pd.concat([trials_n, trials_b], ignore_index=True)
    envs_here = ", ".join(dict.fromkeys(s.env for s in [*specs_n, *specs_beta]))  # the paper's Fig. 3 is on Ant; a budget picks
    parts.append(provenance_block(f"Fig. 3: degree of bootstrapping N and potential penalty beta ({envs_here})", budget, all_trials, run_info,
                                  _dbddpg_note([*specs_n, *specs_beta]), targets=("fig3", "all")))
    if specs_n:
        envs = list(dict.fromkeys(s.env for s in specs_n))
        fig = figures.curves(curves_n, envs, out / "figures" / "fig3_n.png", "Fig. 3 (left): Multi-TD3 for several N, DBDDPG (K=5)")
        parts += ["## Left: degree of bootstrapping N", "",
                  "The paper: increasing N increases the benefit, saturating between N = 10 and N = 20; every N beats DBDDPG (K = 5).", "",
                  f"![Fig. 3 left]({fig.relative_to(out)})", "",
                  summary_table(summarise(trials_n, "last5_return"), f"return (mean of the last {LAST_K} evaluations)"), ""]
    if specs_beta:
        betas = _by_variant(trials_b, "beta")
        summary_b = summarise(trials_b, "last5_return")
        summary_b["beta"] = summary_b.variant.map(betas)
        summary_b = summary_b.sort_values("beta")
        fig = figures.beta_curve(summary_b, out / "figures" / "fig3_beta.png")
        parts += ["## Right: potential penalty beta at N = 5", "",
                  f"Each point: mean of the last {LAST_K} evaluations, averaged over trials (95% bootstrap CI). The paper: reward rises "
                  "with beta up to an optimum, then falls; \"a value of 1e-6 is a good start\" (marked).", "",
                  f"![Fig. 3 right]({fig.relative_to(out)})", "",
                  "| beta | finished / failed | mean | 95% CI | IQM | best |", "|---|---|---|---|---|---|"]
        for r in summary_b.itertuples():
            parts.append(f"| {r.beta:g} | {r.finished} / {r.failed} | {_fmt(r.mean)} | [{_fmt(r.ci_low)}, {_fmt(r.ci_high)}] | {_fmt(r.iqm)} | {_fmt(r.best)} |")
        if summary_b["mean"].notna().any():
            best = summary_b.loc[summary_b["mean"].idxmax()]
            parts += ["", f"Highest mean here: beta = {best.beta:g} ({_fmt(best['mean'])}). " + BUDGET_NOTE.get(budget, "")]
        parts.append("")
    parts += _fig3_claims((curves_n, trials_n), (curves_b, trials_b) if specs_beta else None, budget)
    if specs_n and _separation_on(budget):
        from . import separation

        multi = trials_n[trials_n.algo == "multi_td3"] if len(trials_n) else trials_n
        ns = {int(n): v for v, n in _by_variant(multi, "n_heads").items()}
        if len(ns) >= 2:
            hi, lo = ns[max(ns)], ns[min(ns)]
            parts += separation.section(curves_n, [(f"(4) N={max(ns)} beats N={min(ns)}", hi, lo)],
                                        list(dict.fromkeys(s.env for s in specs_n)), out, "fig3")
    parts.append(failures_section(all_trials))
    return _write(out / "fig3.md", parts)


def _separation_on(budget: str) -> bool:
    """Whether this budget's reports add "when do the curves separate?" (`reproduce.separation` in its budget yaml): budgets
    with enough evaluations along training for the question to have an answer (the long budget's 21)."""
    from omegaconf import OmegaConf

    from ..config import CONF_DIR

    return bool(OmegaConf.load(CONF_DIR / "budget" / f"{budget}.yaml").get("reproduce", {}).get("separation", False))


def _raw_scores(curves: pd.DataFrame, trials: pd.DataFrame) -> pd.DataFrame:
    """Fig. 3's metric per run (mean of the last LAST_K evaluations), as evidence.run_scores' frame (`load_trials`' frames)."""
    scores = []
    for r in trials[trials.status == "finished"].itertuples():
        c = curves[(curves.env == r.env) & (curves.variant == r.variant) & (curves.seed == r.seed)]
        if len(c):
            scores.append({"env": r.env, "variant": r.variant, "seed": r.seed, "score": float(r.last5_return), "norm": float(r.last5_return)})
    return pd.DataFrame(scores, columns=["env", "variant", "seed", "score", "norm"])


def _by_variant(trials: pd.DataFrame, key: str) -> dict[str, float]:
    """variant -> its `key` (n_heads or beta) as `load_trials` read it from the runs' config.yaml, in the variants' order
    (variants whose config has no such value are left out)."""
    if not len(trials):
        return {}
    return {v: g[key].iloc[0] for v, g in trials.dropna(subset=[key]).groupby("variant", sort=False)}


def _fig3_claims(n_frames: tuple[pd.DataFrame, pd.DataFrame], beta_frames: tuple[pd.DataFrame, pd.DataFrame] | None, budget: str) -> list[str]:
    """Claims (4) and (5), by the exact rank tests of harness/report/evidence.py on the Fig. 3 metric (one env), from
    `load_trials`' (curves, trials) of each panel; N and beta as the runs' configs give them."""
    from . import evidence

    lines = ["## Claims check", "", f"On the Fig. 3 metric (one env), {EXACT_RULE} Claim (5) needs the best beta to beat both "
             "ends of the grid: its p is the larger of the two (an intersection-union test).", ""]
    decided: dict[str, float] = {}
    trials_n = n_frames[1]
    multi = trials_n[trials_n.algo == "multi_td3"] if len(trials_n) else trials_n
    ns = {int(n): v for v, n in _by_variant(multi, "n_heads").items()}
    if len(ns) >= 2:
        sc = _raw_scores(*n_frames)
        lo_n, hi_n = min(ns), max(ns)
        on = evidence.envs_of(sc, ns[hi_n], ns[lo_n]) if len(sc) else []
        c = evidence.claim_exact(sc, ns[hi_n], ns[lo_n], on) if on else None
        iqms = ", ".join(f"N={n}: {_fmt(iqm(sc[sc.variant == v].score))}" for n, v in sorted(ns.items())) if len(sc) else "n/a"
        if c is None:
            lines.append(f"- (4) return grows with N: undecided (no finished runs of N={hi_n} and N={lo_n} yet); IQM of the metric by N: {iqms}")
        else:
            decided["(4)"] = c.pvalue
            lines.append(f"- (4) return grows with N: **{c.verdict}**. N={hi_n} against N={lo_n}: {_exact_text(c, f'N={hi_n}', f'N={lo_n}')}; "
                         f"IQM of the metric by N: {iqms}")
    else:
        lines.append("- (4) return grows with N: undecided (fewer than two N at this budget)")
    if beta_frames is not None:
        betas = _by_variant(beta_frames[1], "beta")
        sc = _raw_scores(*beta_frames)
        have = [v for v in sorted(betas, key=betas.get) if len(sc) and ((sc.variant == v).sum() >= 2)]  # the grid's ends: the extreme betas
        if len(have) >= 3:
            by_iqm = {v: iqm(sc[sc.variant == v].score) for v in have}
            best = max(by_iqm, key=by_iqm.get)
            ends = [have[0], have[-1]]
            envs = list(dict.fromkeys(sc.env))
            rivals = [v for v in have if v != best] if best in ends else ends
            cs = [evidence.claim_exact(sc, best, o, envs) for o in rivals]
            p = max(c.pvalue for c in cs)
            beats_all = all(c.verdict == "supported" for c in cs)
            detail = "; ".join(f"{best} against {o}: {_exact_text(c, best, o)}" for o, c in zip(rivals, cs))
            if best in ends:  # the best is an end: the claim is contradicted only if that end beats every other point
                verdict = "contradicted" if beats_all else "undecided"
                lines.append(f"- (5) beta has an interior optimum: **{verdict}** (p = {p:.3g}). The highest IQM is at the end of the grid, {best}; {detail}")
            else:
                verdict = "supported" if beats_all else "undecided"
                lines.append(f"- (5) beta has an interior optimum: **{verdict}** (p = {p:.3g}). The highest IQM is at {best}, inside the grid; {detail}")
            decided["(5)"] = p
        else:
            lines.append("- (5) beta has an interior optimum: undecided (fewer than three beta values with two finished runs)")
    lines += holm_lines(decided, "this report tests exactly")
    lines += ["", BUDGET_NOTE.get(budget, ""), ""]
    return lines


def table1_report(results: dict, budget: str, out: Path, run_info: dict) -> Path:
    """`results`: variant -> profile dict (from harness.profile), plus the experiment's paper numbers."""
    from . import figures

    exp = load_experiment("table1", budget)
    ref = exp.reference
    parts = [provenance_block("Table 1: training and inference time", budget, None, run_info,
                              [f"- protocol: {exp.iterations} training iterations (one env step + one update, no evaluation; paper: 10,000) "
                               f"and {exp.actions} greedy actions on random states (paper: 10,000) per algorithm, on `{exp.env}`, "
                               "one process each, run one after another"
                               + (f", in {exp.rounds} rounds (each variant once a round, {-(-int(exp.iterations) // int(exp.rounds))} iterations "
                                  f"and {-(-int(exp.actions) // int(exp.rounds))} actions each; mean: the mean of the round means)"
                                  if int(exp.get("rounds") or 1) > 1 else ""),
                               f"- DBDDPG: {RECONSTRUCTION_NOTE}"], commits=[r.get("commit") for r in results.values()],
                              concurrency="one profile at a time, whatever --jobs says", targets=("table1", "all"),
                              metas=[r for r in results.values() if isinstance(r, dict)],
                              budget_note=f"Timing only, at the `{budget}` budget: {exp.iterations:,} training iterations and {exp.actions:,} "
                              "actions per algorithm (the paper: 10,000 each). " + ("Too few to rank anything: a check that the code runs."
                                                                                   if int(exp.iterations) < 2000 else
                                                                                   "Wall-clock ratios on this CPU; the paper's hardware differs.")),
             f"Times are normalised by {ref}, as in the paper. The paper used TensorFlow on unspecified hardware; "
             "only the ratios are comparable.", "",
             "| algorithm | training ms/iter (mean ± std) | training, normalised | paper | inference ms/action (mean ± std) "
             "| inference, normalised | paper |", "|---|---|---|---|---|---|---|"]
    base_t = results[ref]["training_ms"]["mean"] if ref in results else np.nan
    base_i = results[ref]["inference_ms"]["mean"] if ref in results else np.nan
    for variant in exp.variants:
        if variant not in results:
            parts.append(f"| {variant} | failed | | | | | |")
            continue
        t, i = results[variant]["training_ms"], results[variant]["inference_ms"]
        pt, pi = exp.paper.training.get(variant), exp.paper.inference.get(variant)
        parts.append(f"| {variant} | {t['mean']:.2f} ± {t['std']:.2f} | {t['mean'] / base_t:.3f} | {'-' if pt is None else pt} "
                     f"| {i['mean']:.3f} ± {i['std']:.3f} | {i['mean'] / base_i:.3f} | {'-' if pi is None else pi} |")
    fig = figures.timing_bars(results, list(exp.variants), ref, dict(exp.paper.training), dict(exp.paper.inference), out / "figures" / "table1.png")
    parts += ["", f"![Table 1]({fig.relative_to(out)})", "", *_table1_claim(results, exp)]
    return _write(out / "table1.md", parts)


def _table1_claim(results: dict, exp) -> list[str]:
    """Claim (6): the paper's runtime order holds here. A pair counts as ordered when the means differ by more than
    four standard errors (the std over the timed iterations / sqrt(iterations)) and, with several rounds, when every
    round orders it the same way; a pair whose order changes between rounds is tied (the machine's drift, not the code)."""
    lines = ["## Claims check", ""]
    rounds = min((len(r.get("rounds") or [r]) for r in results.values()), default=1)
    if rounds > 1:
        lines += [f"{rounds} rounds: a pair is ordered only when all {rounds} rounds order it the same way.", ""]
    for key, paper, label in (("training_ms", dict(exp.paper.training), "training"), ("inference_ms", dict(exp.paper.inference), "inference")):
        names = [v for v in sorted(paper, key=paper.get) if v in results]
        if len(names) < 2:
            lines.append(f"- (6) {label} order of Table 1: undecided (not profiled)")
            continue
        n = {"training_ms": int(exp.iterations), "inference_ms": int(exp.actions)}[key]
        m = {v: results[v][key]["mean"] for v in names}
        se = {v: results[v][key]["std"] / np.sqrt(n) for v in names}
        by_round = {v: [r[key]["mean"] for r in (results[v].get("rounds") or [results[v]])[:rounds]] for v in names}

        def every_round(a: str, b: str, slower: bool, by_round: dict = by_round) -> bool:  # a slower (faster) than b in every round
            return all((x > y) if slower else (x < y) for x, y in zip(by_round[a], by_round[b]))

        flipped = [(a, b) for a, b in zip(names, names[1:]) if m[a] > m[b] + 4 * np.hypot(se[a], se[b]) and every_round(a, b, True)]
        tied = [(a, b) for a, b in zip(names, names[1:]) if (a, b) not in flipped and
                (abs(m[a] - m[b]) <= 4 * np.hypot(se[a], se[b]) or not (every_round(a, b, True) or every_round(a, b, False)))]
        verdict = "contradicted" if flipped else ("undecided" if tied else "supported")
        sym = {pair: ">" for pair in flipped} | {pair: "~" for pair in tied}  # what was measured, pair by pair
        order = f"{names[0]} ({m[names[0]]:.3f} ms)" + "".join(f" {sym.get((a, b), '<')} {b} ({m[b]:.3f} ms)" for a, b in zip(names, names[1:]))
        why = (f"; out of order: {', '.join(f'{a} > {b}' for a, b in flipped)}" if flipped else
               f"; too close to order: {', '.join(f'{a} ~ {b}' for a, b in tied)}" if tied else "")
        lines.append(f"- (6) {label} order of Table 1 (paper: {' < '.join(names)}): **{verdict}** here: {order}{why}")
    return lines + [""]


def precision_report(specs: list[TrialSpec], budget: str, out: Path, run_info: dict) -> Path:
    """bf16 against fp32: each bf16 variant's mean return beside its fp32 twin's trial-to-trial spread."""
    from . import figures

    curves, trials = load_trials(specs)
    summary = summarise(trials, "last5_return")
    envs = list(dict.fromkeys(s.env for s in specs))
    fig = figures.curves(curves, envs, out / "figures" / "precision.png", "fp32 and bf16 autocast: evaluation return (mean, 95% CI)")
    parts = [provenance_block("bf16 autocast against fp32: returns", budget, trials, run_info, targets=("precision",)),
             f"Objective per trial: the mean of the last {LAST_K} evaluations. The question: does a bf16 variant's mean lie "
             "within the range of its fp32 twin's trials (the fp32 trial-to-trial spread)? Speed-ups are in `bench.md`.", "",
             f"![fp32 vs bf16]({fig.relative_to(out)})", "",
             summary_table(summary, f"return (mean of the last {LAST_K} evaluations)"), "",
             "| pair | fp32 trials (min .. max) | bf16 mean | within the fp32 spread? |", "|---|---|---|---|"]
    for env in envs:
        for bf in [v for v in summary.variant.unique() if v.endswith(" bf16")]:
            fp = bf[: -len(" bf16")] + " fp32"
            f32 = trials[(trials.env == env) & (trials.variant == fp) & (trials.status == "finished")].last5_return.dropna()
            b16 = trials[(trials.env == env) & (trials.variant == bf) & (trials.status == "finished")].last5_return.dropna()
            if f32.empty or b16.empty:
                parts.append(f"| {env}: {bf} vs {fp} | n/a | n/a | no finished trials |")
                continue
            inside = f32.min() <= b16.mean() <= f32.max()
            parts.append(f"| {env}: {bf} vs {fp} | {_fmt(f32.min())} .. {_fmt(f32.max())} | {_fmt(b16.mean())} | "
                         f"{'yes' if inside else 'no'} ({len(f32)} fp32, {len(b16)} bf16 trials) |")
    parts += ["", "With this few trials, \"within the spread\" means bf16 shows no effect this budget can detect; "
              "it does not prove bf16 is harmless at the paper's scale.", "", failures_section(trials)]
    return _write(out / "precision.md", parts)


_write = write


# --- the registry -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Report:
    """One report: the experiments whose runs it reads (none for Table 1, which reads profiles) and the pure function that
    renders it, `render(specs by experiment, profiles, budget, out, run_info) -> path`. A report is written when any of its
    experiments has trials (Table 1: when profiles were asked for)."""

    name: str
    experiments: tuple[str, ...]
    render: Callable[[dict, dict | None, str, Path, dict], Path]

    def wanted(self, by_experiment: dict, profiles: dict | None) -> bool:
        return profiles is not None if not self.experiments else any(by_experiment.get(e) for e in self.experiments)


def _render_explore(by_exp: dict, profiles, budget: str, out: Path, run_info: dict) -> Path:
    from .explore import explore_report  # explore.py imports this module

    return explore_report(by_exp["explore"], budget, out, run_info)


REPORTS: dict[str, Report] = {r.name: r for r in (  # in the order they are written (and printed: fig2 first)
    Report("fig2", ("fig2",), lambda e, _p, *a: fig2_report(e["fig2"], *a)),
    Report("fig3", ("fig3_n", "fig3_beta"), lambda e, _p, *a: fig3_report(e.get("fig3_n", []), e.get("fig3_beta", []), *a)),
    Report("table1", (), lambda _e, p, *a: table1_report(p, *a)),
    Report("precision", ("precision",), lambda e, _p, *a: precision_report(e["precision"], *a)),
    Report("explore", ("explore",), _render_explore),
)}

