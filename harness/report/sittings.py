"""Which commands trained a report's runs: the recorded ones (`<out>/reproduce.json`) and, where that file lost a sitting,
the sittings reconstructed from the runs' own `meta.json` timestamps.

A run's `meta.json` holds when its last attempt started and when it finished, the commit it ran under, and its wall time
summed over every attempt. Reconstruction:

1. Trained runs only: a run copied from a twin (`copied_from`) was not trained by the command that made its folder.
2. Sittings: runs sorted by start; a run joins the current sitting when it ran under the same commit and started no later
   than `GAP_S` after the sitting's last finish (with J parallel jobs, trial k+J starts the moment trial k ends), else it
   opens a new one. A command restarted under the same commit right after a stop is not told apart: a reconstructed sitting
   is "at least one invocation".
3. Matching: a recorded command with a finish date covers the sittings that overlap [finished - wall time, finished]; an
   older entry without a date covers the one sitting whose span is within 5% of its wall time (when exactly one fits).
   Every sitting covered by no recorded command is listed as reconstructed.
4. A run whose wall time exceeds its last attempt's span by more than `RESUME_S` was resumed: part of it was trained by an
   earlier attempt whose date is not on disk; the report says how much.
5. A run whose `meta.json` records attempts under more than one commit (`harness.rundir.run_commits`) is listed with each
   commit and the steps trained under it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timedelta

from ..rundir import run_commits

GAP_S = 300.0
RESUME_S = 30.0


def _time(text: str | None) -> datetime | None:
    if not text:
        return None
    try:
        return datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None


@dataclass
class Sitting:
    start: datetime
    end: datetime
    commits: list[str] = field(default_factory=list)
    runs: list[str] = field(default_factory=list)
    earlier_s: float = 0.0  # training time of resumed runs spent in an earlier, undated attempt
    resumed: list[str] = field(default_factory=list)

    @property
    def span_s(self) -> float:
        return (self.end - self.start).total_seconds()


def sittings(runs: list[dict]) -> list[Sitting]:
    """`runs`: dicts with `trial_id` and the run's meta.json keys (`started`, `finished`, `commit`, `wall_time_s`,
    `copied_from`). Finished, trained runs are grouped into sittings (oldest first)."""
    rows = []
    for r in runs:
        start, end = _time(r.get("started")), _time(r.get("finished"))
        if start is None or end is None or r.get("copied_from") or r.get("status", "finished") != "finished":
            continue
        rows.append((start, end, str(r.get("commit") or "unknown"), r))
    rows.sort(key=lambda t: (t[0], t[1]))
    out: list[Sitting] = []
    for start, end, commit, r in rows:
        cur = out[-1] if out else None
        if cur is None or commit != cur.commits[-1] or start > cur.end + timedelta(seconds=GAP_S):
            cur = Sitting(start, end, [commit])
            out.append(cur)
        cur.end = max(cur.end, end)
        cur.runs.append(r["trial_id"])
        earlier = float(r.get("wall_time_s") or 0.0) - (end - start).total_seconds()
        if earlier > RESUME_S:
            cur.earlier_s += earlier
            cur.resumed.append(r["trial_id"])
    return out


def _covered(s: Sitting, history: list[dict]) -> bool:
    for h in history:
        end, wall = _time(h.get("finished")), h.get("wall_time_s")
        if end is not None and wall is not None:
            begin = end - timedelta(seconds=float(wall))
            if s.start <= end and s.end >= begin:
                return True
    return False


def unrecorded(runs: list[dict], history: list[dict]) -> list[Sitting]:
    """The sittings of `runs` that no command in `history` (reproduce.json's entries for this report) covers."""
    found = sittings(runs)
    left = [s for s in found if not _covered(s, history)]
    for h in history:  # an undated entry covers the one sitting its wall time matches
        if _time(h.get("finished")) is None and h.get("wall_time_s"):
            fits = [s for s in left if abs(s.span_s - float(h["wall_time_s"])) <= 0.05 * float(h["wall_time_s"])]
            if len(fits) == 1:
                left.remove(fits[0])
    return left


def lines(runs: list[dict], history: list[dict]) -> list[str]:
    """Report lines for the sittings reproduce.json does not list (none when it lists them all), and for resumed runs."""
    out = []
    for s in unrecorded(runs, history):
        resumed = (f"; {len(s.resumed)} of them resumed, with {s.earlier_s / 60:.1f} min trained in an earlier, undated attempt"
                   if s.resumed else "")
        out.append(f"  - reconstructed from the runs' meta.json (not in reproduce.json): at least one invocation, "
                   f"{s.start:%Y-%m-%d %H:%M} to {s.end:%H:%M} UTC ({s.span_s / 60:.1f} min), {len(s.runs)} trials trained, "
                   f"commit {', '.join(c[:7] for c in s.commits)}{resumed}")
    for s in sittings(runs):
        if s.resumed and _covered(s, history):
            out.append(f"  - {len(s.resumed)} trials of the command finished {s.end:%Y-%m-%d %H:%M} UTC were resumed: "
                       f"{s.earlier_s / 60:.1f} min of their training ran in an earlier command not in reproduce.json "
                       f"(reconstructed from their meta.json: wall time beyond the last attempt's span)")
    known = lambda v: "?" if v is None else v  # a SIGKILLed attempt could not say where it got to
    for r in runs:
        if len(run_commits(r)) > 1:
            attempts = [a for a in r.get("attempts") or [] if isinstance(a, dict)]
            parts = ", ".join(f"{str(a.get('commit'))[:7]} (steps {known(a.get('from_step'))}-{known(a.get('to_step'))})" for a in attempts)
            out.append(f"  - `{r['trial_id']}` was trained under {len(run_commits(r))} commits, by attempt: {parts}")
    return out
