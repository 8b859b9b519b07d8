"""Which commands trained a report's runs: the recorded ones (`<out>/reproduce.json`) and, where that file lost a sitting,
the sittings reconstructed from the runs' own `meta.json`.

A run's `meta.json` lists its `attempts` (each process that trained it: commit, start, end, steps); a run recorded before
attempts were holds its last attempt's start and finish, and its wall time summed over every attempt. Reconstruction:

1. Attempts: every attempt of every finished, trained run (a run copied from a twin, `copied_from`, was not trained by
   the command that made its folder). An attempt with no dates is left out (it cannot be placed); a run recorded before
   attempts were is one dated attempt plus, when its wall time exceeds that attempt's span by more than `RESUME_S`, an
   undated earlier part (it was resumed).
2. Credit: a recorded command that lists the trials it trained (`trials`) is credited with exactly those; any other
   recorded command with a finish date (or a start) is credited with the attempts that lie within its window [start,
   end] (`SLACK_S` either side), the latest-starting command when several windows hold one. So a command is never
   credited with a trial another command trained while it waited, nor one command's resumed minutes with another's.
3. Sittings: the attempts no recorded command holds, sorted by start; an attempt joins the current sitting when it ran
   under the same commit and started no later than `GAP_S` after the sitting's last end, else it opens a new one. A
   command restarted under the same commit right after a stop is not told apart: a reconstructed sitting is "at least
   one invocation". An undated entry of reproduce.json covers the one sitting whose span is within 5% of its wall time.
4. Resumed runs: an undated earlier part is placed, by time, in the latest sitting (recorded or reconstructed) that
   began early enough to hold it and ended before the run's next attempt began; the report says it was placed by time,
   and where no sitting fits, that it ran in an earlier command not in reproduce.json.
5. A run whose attempts ran under more than one commit (`harness.rundir.run_commits`) is listed with each commit and the
   steps trained under it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timedelta

from ..rundir import run_commits
from ..status import FINISHED

GAP_S = 300.0
RESUME_S = 30.0
SLACK_S = 60.0  # a command's recorded start and end against its trials' own clocks (it composes its plan before its first trial)


def _time(text: str | None) -> datetime | None:
    if not text:
        return None
    try:
        return datetime.fromisoformat(str(text).replace("Z", "+00:00"))
    except ValueError:
        return None


@dataclass
class Attempt:
    """One process's training of one run: its dates, commit, whether it finished the run, and (a run recorded before
    attempts were) the undated training before it."""

    trial_id: str
    start: datetime
    end: datetime
    commit: str
    finished: bool = True
    earlier_s: float = 0.0
    trial: str | None = None  # the trial's id (`<experiment>/<env>/<variant>/seed<k>`), as a command records what it trained


@dataclass
class Sitting:
    """A span of training: its dates and commits, the runs it finished (`runs`), those it trained in part (`parts`, with
    `part_s` their time), and its runs that resumed an undated earlier part (`resumed`, `earlier_s`)."""

    start: datetime
    end: datetime
    commits: list[str] = field(default_factory=list)
    runs: list[str] = field(default_factory=list)
    earlier_s: float = 0.0
    resumed: list[str] = field(default_factory=list)
    parts: list[str] = field(default_factory=list)
    part_s: float = 0.0
    command: int | None = None  # the recorded command it is (its index in the history), None: reconstructed

    @property
    def span_s(self) -> float:
        return (self.end - self.start).total_seconds()

    def add(self, a: Attempt) -> None:
        self.start, self.end = min(self.start, a.start), max(self.end, a.end)
        if a.commit not in self.commits:
            self.commits.append(a.commit)
        (self.runs if a.finished else self.parts).append(a.trial_id)
        if not a.finished:
            self.part_s += (a.end - a.start).total_seconds()
        if a.earlier_s > RESUME_S:
            self.earlier_s += a.earlier_s
            self.resumed.append(a.trial_id)


def _trained(r: dict) -> bool:
    return not r.get("copied_from") and r.get("status", FINISHED) == FINISHED


def _dated(r: dict) -> list[Attempt]:
    """The attempts of a run's `attempts` list that carry both dates (a process killed without a word has no end)."""
    out = []
    for a in r.get("attempts") or []:
        start, end = _time(a.get("started")), _time(a.get("ended"))
        if isinstance(a, dict) and start is not None and end is not None:
            out.append(Attempt(r["trial_id"], start, end, str(a.get("commit") or "unknown"), a.get("status") == FINISHED, 0.0, r.get("trial")))
    return out


def attempts(runs: list[dict]) -> list[Attempt]:
    """Every dated attempt of the finished, trained runs, oldest first (see the module's docstring)."""
    out = []
    for r in runs:
        if not _trained(r):
            continue
        dated = _dated(r)
        if dated and dated[-1].finished:
            out += dated
            continue
        start, end = _time(r.get("started")), _time(r.get("finished"))
        if start is None or end is None:
            continue
        earlier = float(r.get("wall_time_s") or 0.0) - (end - start).total_seconds()
        out.append(Attempt(r["trial_id"], start, end, str(r.get("commit") or "unknown"), True, earlier if earlier > RESUME_S else 0.0,
                           r.get("trial")))
    return sorted(out, key=lambda a: (a.start, a.end))


def _window(h: dict) -> tuple[datetime, datetime] | None:
    """A recorded command's [start, end]: from its finish and wall time, else from its start and the wall time last recorded."""
    end, started, wall = _time(h.get("finished")), _time(h.get("started")), h.get("wall_time_s")
    if end is not None and wall is not None:
        return end - timedelta(seconds=float(wall)), end
    if started is not None and wall is not None:
        return started, started + timedelta(seconds=float(wall))
    return None


def _fits(a: Attempt, history: list[dict]) -> list[tuple[datetime, int]]:
    """(window start, index) of every recorded command whose window holds attempt `a` (SLACK_S either side)."""
    slack = timedelta(seconds=SLACK_S)
    windows = [(_window(h), i) for i, h in enumerate(history)]
    return [(w[0], i) for w, i in windows if w is not None and w[0] - slack <= a.start and a.end <= w[1] + slack]


def _holder(a: Attempt, history: list[dict]) -> int | None:
    """The recorded command that trained attempt `a` (see 2. in the module's docstring), None when none did: one that
    lists the trial, else the latest-starting one that lists nothing."""
    fits = _fits(a, history)
    named = [i for _, i in fits if isinstance(history[i].get("trials"), list) and (a.trial or a.trial_id) in history[i]["trials"]]
    unnamed = [(start, i) for start, i in fits if not isinstance(history[i].get("trials"), list)]
    return named[-1] if named else (max(unnamed)[1] if unnamed else None)


def cluster(found: list[Attempt]) -> list[Sitting]:
    """Attempts grouped into sittings: same commit, each starting within GAP_S of the sitting's last end."""
    out: list[Sitting] = []
    for a in found:
        cur = out[-1] if out else None
        if cur is None or a.commit != cur.commits[-1] or a.start > cur.end + timedelta(seconds=GAP_S):
            cur = Sitting(a.start, a.end)
            out.append(cur)
        cur.add(a)
    return out


def sittings(runs: list[dict]) -> list[Sitting]:
    """`runs`: dicts with `trial_id` and the run's meta.json keys. Every attempt grouped into sittings (oldest first)."""
    return cluster(attempts(runs))


def _undated_covers(history: list[dict], left: list[Sitting]) -> list[Sitting]:
    for h in history:  # an undated entry covers the one sitting its wall time matches
        if _time(h.get("finished")) is None and _time(h.get("started")) is None and h.get("wall_time_s"):
            fits = [s for s in left if abs(s.span_s - float(h["wall_time_s"])) <= 0.05 * float(h["wall_time_s"])]
            if len(fits) == 1:
                left.remove(fits[0])
    return left


@dataclass
class Reconstruction:
    """The recorded commands' sittings (with the attempts credited to each), the sittings no recorded command holds, and
    every attempt (an undated earlier part placed in a sitting has its `earlier_s` negated)."""

    recorded: list[Sitting]
    lost: list[Sitting]
    found: list[Attempt]


def reconstruct(runs: list[dict], history: list[dict]) -> Reconstruction:
    found = attempts(runs)
    recorded: dict[int, Sitting] = {}
    lost = []
    for a in found:
        i = _holder(a, history)
        if i is None:
            lost.append(a)
            continue
        if i not in recorded:
            recorded[i] = Sitting(a.start, a.end, command=i)
        recorded[i].add(a)
    left = _undated_covers(history, cluster(lost))
    _place_earlier_parts(found, [*recorded.values(), *left])
    return Reconstruction(sorted(recorded.values(), key=lambda s: s.command), left, found)


def _place_earlier_parts(found: list[Attempt], every: list[Sitting]) -> None:
    """Each undated earlier part in the latest sitting that began early enough for it and ended before its run resumed."""
    for a in found:
        if a.earlier_s <= RESUME_S:
            continue
        latest = a.start - timedelta(seconds=a.earlier_s)
        fits = [s for s in every if s.start <= latest and s.end <= a.start and a.trial_id not in s.runs]
        if fits:
            home = max(fits, key=lambda s: s.end)
            home.parts.append(a.trial_id)
            home.part_s += a.earlier_s
            a.earlier_s = -a.earlier_s  # placed: its sitting says where it ran


def unrecorded(runs: list[dict], history: list[dict]) -> list[Sitting]:
    """The sittings of `runs` that no command in `history` (reproduce.json's entries for this report) holds."""
    return reconstruct(runs, history).lost


def credited(runs: list[dict], history: list[dict]) -> dict[int, int]:
    """history index -> how many runs that recorded command finished, from the runs' own meta.json."""
    return {s.command: len(s.runs) for s in reconstruct(runs, history).recorded}


def _when(s: Sitting) -> str:
    return f"{s.start:%Y-%m-%d %H:%M} to {s.end:%H:%M} UTC"


def _parts(s: Sitting) -> str:
    if not s.parts:
        return ""
    return f" and {len(s.parts)} more in part ({s.part_s / 60:.1f} min of trials resumed later; placed by time)"


def _earlier(found: list[Attempt], s: Sitting) -> tuple[float, float]:
    """(minutes of `s`'s resumed runs placed in an earlier sitting, minutes placed nowhere)."""
    mine = [a for a in found if a.trial_id in s.resumed and s.start <= a.start <= s.end]
    return sum(-a.earlier_s for a in mine if a.earlier_s < 0) / 60, sum(a.earlier_s for a in mine if a.earlier_s > 0) / 60


def _resumed_text(found: list[Attempt], s: Sitting) -> str:
    """'; 2 of them resumed, with 10.3 min trained in an earlier, undated attempt' (or in a sitting listed here)."""
    placed, lost = _earlier(found, s)
    where = ([f"{placed:.1f} min trained in an earlier sitting listed here (placed by time)"] if placed else []) + \
            ([f"{lost:.1f} min trained in an earlier, undated attempt"] if lost else [])
    return f"; {len(s.resumed)} of them resumed, with " + " and ".join(where) if where else ""


def _recorded_resumed(found: list[Attempt], s: Sitting) -> str:
    placed, lost = _earlier(found, s)
    where = ("ran in an earlier sitting listed here (placed by time; " if placed and not lost else
             "ran in an earlier command not in reproduce.json (")
    return (f"  - {len(s.resumed)} trials of the command finished {s.end:%Y-%m-%d %H:%M} UTC were resumed: {placed + lost:.1f} min of "
            f"their training {where}reconstructed from their meta.json: wall time beyond the last attempt's span)")


def _commit_lines(runs: list[dict]) -> list[str]:
    known = lambda v: "?" if v is None else v  # a SIGKILLed attempt could not say where it got to
    out = []
    for r in runs:
        if len(run_commits(r)) > 1:
            steps = [a for a in r.get("attempts") or [] if isinstance(a, dict)]
            parts = ", ".join(f"{str(a.get('commit'))[:7]} (steps {known(a.get('from_step'))}-{known(a.get('to_step'))})" for a in steps)
            out.append(f"  - `{r['trial_id']}` was trained under {len(run_commits(r))} commits, by attempt: {parts}")
    return out


def lines(runs: list[dict], history: list[dict]) -> list[str]:
    """Report lines for the sittings reproduce.json does not list (none when it lists them all), and for resumed runs."""
    rec = reconstruct(runs, history)
    out = [f"  - reconstructed from the runs' meta.json (not in reproduce.json): at least one invocation, {_when(s)} "
           f"({s.span_s / 60:.1f} min), {len(s.runs)} trials trained{_parts(s)}, commit {', '.join(c[:7] for c in s.commits)}"
           f"{_resumed_text(rec.found, s)}" for s in rec.lost]
    out += [_recorded_resumed(rec.found, s) for s in rec.recorded if s.resumed]
    return out + _commit_lines(runs)
