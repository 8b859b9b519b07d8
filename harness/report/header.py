"""A report's header: its budget, the trials it counts, the commits and machines they ran on, and the commands that made them.

`gather(run_info)` asks the world once (git, the installed versions, this CPU, which recorded commands still run) and
returns a `Context`; `block(...)` renders the header from a `Context` and the trials alone, with no file, git or
process-table call, so a report is a pure function of what was gathered.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..rundir import run_commits
from ..status import ALTERED, FAILED, FINISHED, INTERRUPTED, RESUMABLE, RUNNING, SAYS_FINISHED_NOT_COUNTED, STOPPED, host_name, pid_alive
from . import sittings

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


def budget_note(budget: str, budget_yaml=None) -> str:
    """What a report says of its budget: the budget yaml's own `note`, where it has one, else the note above ("" for none)."""
    note = budget_yaml.get("note") if budget_yaml is not None else None
    return str(note) if note else BUDGET_NOTE.get(budget, "")


@dataclass(frozen=True)
class Context:
    """What a report says of where it was made, gathered before rendering: the renderer's commit, versions and CPU, and
    reproduce.json's record of the commands (a `running` entry resolved by `resolve_history`: never `running` unless its
    process lives)."""

    commit: str
    versions: dict[str, str]
    cpu: str
    cores: int
    run_info: dict = field(default_factory=dict)


def resolved_status(h: dict, here: str) -> str | None:
    """A recorded command's status as it stands: a `running` entry recorded on this host (`here`) whose process no longer
    lives ended without saying so (SIGKILL, a machine's end), so it reads `interrupted`; one recorded on another host, or
    with no host recorded, cannot be checked from here: 'running, not confirmed'."""
    status = h.get("status")
    if status != RUNNING:
        return status
    host = h.get("host")
    if host is None:
        return "running, not confirmed: its host is not recorded"
    if host != here:
        return f"running, not confirmed: recorded on host {host}, not this one"
    return RUNNING if pid_alive(h.get("pid"), h.get("started")) else INTERRUPTED


def resolve_history(history: list[dict], here: str | None = None) -> list[dict]:
    """Each recorded command as it ended (`resolved_status`; `here`: this host's name)."""
    here = host_name() if here is None else here
    return [{**h, "status": resolved_status(h, here)} if h.get("status") == RUNNING else h for h in history]


def gather(run_info: dict) -> Context:
    """The renderer's side of the header, asked once per command (git, installed versions, /proc/cpuinfo, the process table)."""
    from .. import provenance

    versions = {k: v for k, v in provenance.versions().items() if v != "not installed"}
    info = {**run_info, "history": resolve_history(list(run_info.get("history") or []))}
    return Context(provenance.git_commit(), versions, provenance.cpu_model(), int(provenance.machine("cpu")["cores"]), info)


# --- the lines ----------------------------------------------------------------------------------------------------------
def _wall_time_line(run_info: dict) -> str:
    command = run_info.get("command", "python -m harness reproduce")
    wall = run_info.get("wall_time_s")
    if wall is None or not np.isfinite(wall):  # --report-only: nothing ran, so no command time to claim
        return f"- wall time of the command: n/a, re-rendered from existing runs (`{command}`)"
    return f"- wall time of the command: {wall / 60:.1f} min (`{command}`)"


def _made_nothing(h: dict) -> bool:
    return h.get("trials_trained") == 0 and h.get("profiles_made") == 0  # both recorded, both zero


def _command_line(h: dict, credit: sittings.Credit | None = None) -> str:
    """One recorded command: its wall time, parallel jobs, what it trained (`sittings.trained_text`) and how it ended."""
    status = h.get("status", FINISHED)
    when = f", finished {h['finished'].replace('T', ' ').rstrip('Z')} UTC" if h.get("finished") else ""
    if status != FINISHED:
        when = f", {status} (wall time as last recorded)"
    trained = sittings.trained_text(h, credit)
    trained += f", {h['profiles_made']} profiles" if h.get("profiles_made") else ""
    wall = f"{h['wall_time_s'] / 60:.1f} min" if h.get("wall_time_s") is not None else "wall time unknown"
    corrected = "; its entry corrected in reproduce.json (see its `corrected` note)" if h.get("corrected") else ""
    return f"  - `{h['command']}`: {wall}, {h.get('jobs') or '?'} parallel{trained}{when}{corrected}"


PARTIAL = (INTERRUPTED, FAILED, RUNNING, STOPPED, RESUMABLE)  # a run trained in part: its attempts count as parts


def trained_runs(trials: pd.DataFrame | None) -> list[dict]:
    """The runs' meta.json (finished, or trained in part), each with its `trial_id` (its run directory) and `trial` (its
    trial id), for `sittings.derive`. An altered run's meta.json (its seal broken) is not believed, so it is left out."""
    if trials is None or "record" not in trials:
        return []
    return [{**(r.record.meta or {}), "trial_id": r.run_dir, "trial": getattr(r, "trial", None)} for r in trials.itertuples()
            if (r.status == FINISHED or r.status in PARTIAL) and r.record is not None and isinstance(r.record.meta, dict)]


def report_commands(run_info: dict, targets: tuple[str, ...]) -> list[dict]:
    """The recorded commands of this report's targets that made something (or did not say)."""
    return [h for h in run_info.get("history") or [] if h.get("target") in targets and not _made_nothing(h)]


def history_lines(run_info: dict, targets: tuple[str, ...], trials: pd.DataFrame | None = None) -> list[str]:
    """The training commands (from `<out>/reproduce.json`, statuses resolved by `gather`) that made this report's runs,
    each with its wall time, what it trained (derived from the runs' attempts and the entries' own records,
    `harness/report/sittings.py`) and how it ended; then what no entry is credited with, said as not recorded."""
    rows = report_commands(run_info, targets)
    runs = trained_runs(trials)
    derived = sittings.derive(runs, rows)
    rest = sittings.lines(runs, rows, derived) if runs else []
    if not rows and not rest:
        return []
    record = run_info.get("record", "reproduce.json")  # a sweep's report: its study's own record, `<study>.json`
    return [f"- the commands that trained these runs (from `{record}`; wall time of each, on the machine that ran it):",
            *[_command_line(h, derived.credits.get(i)) for i, h in enumerate(rows)], *rest]


def jobs_text(run_info: dict, targets: tuple[str, ...]) -> str:
    """'2 parallel trials': the --jobs of the commands that trained the runs (each named below where they differ), else
    of the command at hand."""
    jobs = sorted({int(h["jobs"]) for h in report_commands(run_info, targets) if h.get("jobs")})
    if len(jobs) > 1:
        return f"{' or '.join(map(str, jobs))} parallel trials (by command, below)"
    return f"{jobs[0] if jobs else run_info.get('jobs', '?')} parallel trials"


def counted(values: list[str]) -> str:
    """'a' when every run agrees, else 'a (3 runs) or b (2 runs)', the most common first."""
    counts = Counter(values).most_common()
    return counts[0][0] if len(counts) == 1 else " or ".join(f"{v} ({n} run{'s' * (n != 1)})" for v, n in counts)


def _recorded(metas: list[dict]) -> tuple[list[dict], list[str]]:
    versions = [m["versions"] for m in metas if isinstance(m.get("versions"), dict)]
    cpus = [str(m["machine"]["host_cpu"]) for m in metas if isinstance(m.get("machine"), dict) and "host_cpu" in m["machine"]]
    return versions, cpus


def _ran(metas: list[dict], here: dict[str, str]) -> tuple[list[str], dict[str, list[str]], list[str]]:
    """(package names, each package's versions as the runs recorded them, the runs' CPUs)."""
    runs_versions, runs_cpus = _recorded(metas)
    names = list(here) + sorted({k for v in runs_versions for k in v} - set(here))
    ran = {k: [str(v[k]) for v in runs_versions if v.get(k, "not installed") != "not installed"] for k in names}
    return names, ran, runs_cpus


def environment_lines(metas: list[dict], ctx: Context, concurrency: str | None, targets: tuple[str, ...] = ()) -> list[str]:
    """The versions and CPU the runs recorded (meta.json, profile.json), and, where they differ, the ones this report was rendered
    with: a report re-rendered elsewhere or later must not pass the renderer's machine off as the runs'."""
    here, run_info = ctx.versions, ctx.run_info
    names, ran, runs_cpus = _ran(metas, here)
    how = f"device `{run_info.get('device', 'cpu')}`, {concurrency or jobs_text(run_info, targets)}, 1 torch thread each"
    if all(set(ran[k]) <= {here.get(k)} for k in names) and set(runs_cpus) <= {ctx.cpu}:  # what this machine has, or nothing
        return [f"- versions: {', '.join(f'{k} {v}' for k, v in here.items())}", f"- machine: {ctx.cpu}, {ctx.cores} cores; {how}"]
    shown = ", ".join(f"{k} {counted(ran[k])}" for k in names if ran[k])
    differs = ", ".join(f"{k} {v}" for k, v in here.items() if set(ran.get(k) or []) != {v} and ran.get(k)) or "the same versions"
    return [f"- versions of the runs (as they recorded them): {shown}",
            f"- machine of the runs: {counted(runs_cpus) if runs_cpus else 'not recorded'}; {how}",
            f"- this report was rendered with {differs}, on {ctx.cpu} ({ctx.cores} cores)"]


def _has_records(trials: pd.DataFrame | None) -> bool:
    return trials is not None and len(trials) > 0 and "record" in trials


def run_commits_of(trials: pd.DataFrame | None) -> list[str]:
    """Every attempt's commit of every trial (`rundir.run_commits`), else meta.json's one commit per trial; an `altered`
    run's meta.json (its seal broken) is not believed, so its commits are left out."""
    if trials is not None and len(trials):
        trials = trials[trials.status != ALTERED]
    if _has_records(trials):
        return [c for r in trials.itertuples() for c in (run_commits(r.record.meta) if r.record is not None else [r.commit])]
    return list(trials.commit.dropna()) if trials is not None and len(trials) else []


def metas_of(trials: pd.DataFrame | None) -> list[dict]:
    if not _has_records(trials):
        return []
    return [r.record.meta for r in trials.itertuples() if r.record is not None and isinstance(r.record.meta, dict)]


def trial_lines(trials: pd.DataFrame, unit: str) -> list[str]:
    """How many trials, finished, failed, missing and not counted, and the training time summed over them."""
    n_fin, n_fail = int((trials.status == FINISHED).sum()), int((trials.status == FAILED).sum())
    n_out = int(trials.status.isin(SAYS_FINISHED_NOT_COUNTED).sum())  # say finished, fail a check: listed under "Runs not counted"
    counts = (f"- {unit}: {len(trials)} ({n_fin} finished, {n_fail} failed, {len(trials) - n_fin - n_fail - n_out} missing"
              + (f", {n_out} not counted: see \"Runs not counted\"" if n_out else "") + ")")
    copied = trials.copied_from.notna() if "copied_from" in trials else pd.Series(False, index=trials.index)
    note = (f"; {int(copied.sum())} finished trials are copies of an identical run (same config and seed, `copied_from` in"
            " their meta.json), trained once and not counted again") if copied.any() else ""
    altered = trials.status == ALTERED  # its meta.json's seal is broken: its recorded wall time is not believed
    note += f"; the {int(altered.sum())} altered run(s)' recorded times left out" if altered.any() else ""
    return [counts, f"- training wall time: {trials.wall_time_s[~copied & ~altered].sum() / 3600:.2f} h summed over {unit}{note}"]


def block(title: str, budget: str, note: str, ctx: Context, trials: pd.DataFrame | None, extra: list[str] = (), unit: str = "trials",
          commits: list[str] | None = None, concurrency: str | None = None, targets: tuple[str, ...] = (),
          metas: list[dict] | None = None) -> str:
    """The header. `note`: what the budget's numbers can say; `commits`: the runs' commits when they are not trials' (Table
    1's profiles); `concurrency`: how the runs shared the machine, when not `jobs` parallel trials (profiles run one at a
    time); `metas`: what the runs recorded of their versions and machine, when they are not trials' meta.json."""
    commits = sorted({c for c in (run_commits_of(trials) if commits is None else commits) if c})
    metas = metas_of(trials) if metas is None else metas
    lines = [f"# {title}", "", f"**Budget: `{budget}`.** " + note, ""]
    if trials is not None and len(trials):
        lines += trial_lines(trials, unit)
    lines += [f"- commit(s) of the runs: {', '.join(f'`{c}`' for c in commits) or 'n/a'}",
              f"- report generated by commit `{ctx.commit}`",
              *environment_lines(metas, ctx, concurrency, targets),
              _wall_time_line(ctx.run_info), *history_lines(ctx.run_info, targets, trials),
              *extra, ""]
    return "\n".join(lines)
