"""Which recorded commands (`<out>/reproduce.json`'s entries) trained a report's runs, derived from the records alone: each
run's `meta.json` `attempts` and each entry's own fields. Nothing is placed by time; what no record says is "not recorded".

An attempt is one process's training of one run (commit, start, end, status; since issue 33 also host, pid, command and
the `sitting` that launched it). A run recorded before attempts were is one attempt: its last one, with the run's start,
finish and commit.

1. Ids. An attempt that names a `sitting` belongs to the entry with that id, exactly. One recorded with `sitting: null`
   was launched by no reproduce command (a `train` alone), as its own `command` says. One naming an id that no entry
   here holds is listed as such (its entry is lost).
2. Recorded trials. An attempt recorded before ids (no `sitting` key) that finished its run belongs to the entry whose
   `trials` list names the run: those lists name the trials the command's own processes finished.
3. Derived, for the other attempts recorded before ids. An entry could have trained such an attempt when it is an old
   entry itself (an entry with a sitting id names every attempt it launched), its `--only` globs select the trial, its
   `trials` list (if it has one) does not leave the run out (for the attempt that finished it), and its dates do not
   exclude the attempt: an attempt that ended before the command began, or began after it finished, by more than
   SLACK_S, was not its. Dates only exclude, never place; an entry with no date, or an attempt with none, is no
   candidate (nothing could exclude the one from the other). Then, until nothing changes: an attempt with one candidate
   is that entry's, and an entry that counted k trials (`trials_trained`) whose candidates are exactly what it lacks of
   k gets them. Two entries that each claim the same attempt get neither; an entry derived more trials than it counted
   gets none (which ones: not recorded). This credit rests on the commands' own counts and on one assumption, that some
   recorded command trained the attempt, so the header prints it as derived, with its basis.
4. The rest: not recorded. The header lists them with what their own meta.json records (trial ids, the dates of their
   attempts, commits), not grouped into guessed sittings.
5. A run recorded before attempts were holds its wall time summed over every attempt: time beyond its one dated span
   (more than RESUME_S) was trained in an earlier attempt, whose sitting is not recorded.
6. A run whose attempts ran under more than one commit (`harness.rundir.run_commits`) is listed with each commit and the
   steps trained under it.
"""

from __future__ import annotations

import fnmatch
import shlex
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timedelta

from ..rundir import run_commits
from ..status import FINISHED

RESUME_S = 30.0
SLACK_S = 60.0  # a command's recorded start and end against its trials' own clocks (it composes its plan before its first trial)
NOT_RECORDED = "not recorded"


def _time(text: str | None) -> datetime | None:
    if not text:
        return None
    try:
        return datetime.fromisoformat(str(text).replace("Z", "+00:00"))
    except ValueError:
        return None


@dataclass(eq=False)
class Attempt:
    """One process's training of one run: `run` (its key, the run directory), `trial` (its trial id, as `--only` and a
    `trials` list name it), dates, commit, whether it finished the run, the sitting it names (`named`: recorded with a
    `sitting` key, so None there is a fact: no reproduce command), and (a run recorded before attempts were) the wall
    time trained in an earlier, unrecorded attempt."""

    run: str
    trial: str
    start: datetime | None
    end: datetime | None
    commit: str
    finishing: bool
    sitting: str | None = None
    named: bool = False
    command: str | None = None
    earlier_s: float = 0.0


@dataclass
class Credit:
    """What one entry trained, as derived: the runs it finished, its attempts that did not finish a run (`parts`), and how
    it is known: `ids` (its sitting id, named by the attempts), `trials` (its own list), `old` (neither: derived, step 3)."""

    how: str
    finished: list[Attempt] = field(default_factory=list)
    parts: list[Attempt] = field(default_factory=list)
    refused: bool = False  # derived more than it counted: none of them credited


@dataclass
class Derivation:
    """Each entry's credit (by its index in the history), and the attempts no entry is credited with: `unplaced` (recorded
    before ids, no record says whose), `outside` (recorded `sitting: null`: no reproduce command), `foreign` (naming a
    sitting id that no entry here holds)."""

    credits: dict[int, Credit]
    unplaced: list[Attempt]
    outside: list[Attempt]
    foreign: list[Attempt]
    found: list[Attempt]


# --- the attempts -------------------------------------------------------------------------------------------------------
def _trained(r: dict) -> bool:
    return not r.get("copied_from")  # a copy of a twin was not trained by the command that made its folder


def _listed(r: dict, key: str, finished: bool) -> list[Attempt]:
    """A run's `attempts`, each an Attempt; the last one finished the run when the run is finished."""
    rows = [a for a in r.get("attempts") or [] if isinstance(a, dict)]
    return [Attempt(key, str(r.get("trial") or key), _time(a.get("started")), _time(a.get("ended")), str(a.get("commit") or "unknown"),
                    finished and i == len(rows) - 1 and a.get("status") == FINISHED, a.get("sitting"), "sitting" in a, a.get("command"))
            for i, a in enumerate(rows)]


def _run_attempts(r: dict) -> list[Attempt]:
    key, finished = str(r["trial_id"]), r.get("status", FINISHED) == FINISHED
    listed = _listed(r, key, finished)
    if listed:
        return listed
    start, end = _time(r.get("started")), _time(r.get("finished"))
    span = (end - start).total_seconds() if start is not None and end is not None else None
    earlier = float(r.get("wall_time_s") or 0.0) - span if span is not None else 0.0
    return [Attempt(key, str(r.get("trial") or key), start, end, str(r.get("commit") or "unknown"), finished,
                    earlier_s=earlier if earlier > RESUME_S else 0.0)]


def attempts(runs: list[dict]) -> list[Attempt]:
    """Every attempt of every trained run (`runs`: dicts with `trial_id`, optionally `trial`, and the run's meta.json keys)."""
    return [a for r in runs if _trained(r) for a in _run_attempts(r)]


# --- what an entry could have trained -----------------------------------------------------------------------------------
def only_patterns(command: str) -> list[str] | None:
    """The `--only` globs of a recorded command line ([] for none: it selects every trial of its target); None when the
    line does not parse."""
    try:
        words = shlex.split(command)
    except ValueError:
        return None
    return ([w.split("=", 1)[1] for w in words if w.startswith("--only=")]
            + [words[i + 1] for i, w in enumerate(words[:-1]) if w == "--only"])


def _selects(h: dict, trial: str) -> bool:
    patterns = only_patterns(str(h.get("command") or ""))
    return patterns is not None and (not patterns or any(fnmatch.fnmatchcase(trial, p) for p in patterns))


def _dates(h: dict) -> tuple[datetime | None, datetime | None]:
    """An entry's start (recorded, else its finish less its wall time) and, for a command that finished, its end."""
    started, finished, wall = _time(h.get("started")), _time(h.get("finished")), h.get("wall_time_s")
    if started is None and finished is not None and wall is not None:
        started = finished - timedelta(seconds=float(wall))
    return started, finished if h.get("status", FINISHED) == FINISHED else None


def _admits(h: dict, a: Attempt) -> bool:
    """Whether entry `h`, an old one, could have trained attempt `a` (step 3 of the module's docstring)."""
    if h.get("sitting") or not _selects(h, a.trial):
        return False
    if a.finishing and isinstance(h.get("trials"), list):
        return False  # its list names what it finished, and not this run (else step 2 had credited it)
    began, ended = _dates(h)
    slack, last = timedelta(seconds=SLACK_S), a.end or a.start
    if began is None or last is None:  # nothing could exclude it: no candidate
        return False
    return not last < began - slack and not (ended is not None and a.start is not None and a.start > ended + slack)


def _count(h: dict) -> int | None:
    k = h.get("trials_trained")
    return k if isinstance(k, int) and not isinstance(k, bool) and not isinstance(h.get("trials"), list) else None


# --- the derivation -----------------------------------------------------------------------------------------------------
def _credits(history: list[dict]) -> dict[int, Credit]:
    return {i: Credit("ids" if h.get("sitting") else "trials" if isinstance(h.get("trials"), list) else "old") for i, h in enumerate(history)}


def _add(c: Credit, a: Attempt) -> None:
    (c.finished if a.finishing else c.parts).append(a)


def _listed_by(history: list[dict], a: Attempt) -> list[int]:
    return [i for i, h in enumerate(history) if isinstance(h.get("trials"), list) and a.trial in h["trials"] and not h.get("sitting")]


def _by_record(found: list[Attempt], history: list[dict], credits: dict[int, Credit]) -> tuple[list[Attempt], list[Attempt], list[Attempt]]:
    """Steps 1 and 2: credit what the ids and the `trials` lists say; return (pending, outside, foreign)."""
    ids = {h["sitting"]: i for i, h in enumerate(history) if h.get("sitting")}
    pending, outside, foreign = [], [], []
    for a in found:
        listed = _listed_by(history, a) if a.finishing and not a.named else []
        if a.sitting is not None and a.sitting in ids:
            _add(credits[ids[a.sitting]], a)
        elif a.sitting is not None:
            foreign.append(a)
        elif a.named:
            outside.append(a)
        elif len(listed) == 1:
            _add(credits[listed[0]], a)
        else:
            pending.append(a)
    return pending, outside, foreign


def _proposals(open_: list[Attempt], cands: dict[Attempt, list[int]], history: list[dict], credits: dict[int, Credit]) -> dict[Attempt, set[int]]:
    """Who claims each open attempt this round: its one candidate, and every counting entry that needs all its candidates."""
    out: dict[Attempt, set[int]] = defaultdict(set)
    for a in open_:
        if len(cands[a]) == 1:
            out[a].add(cands[a][0])
    for i, h in enumerate(history):
        k = _count(h)
        pool = [a for a in open_ if a.finishing and i in cands[a]]
        if k is not None and pool and len(credits[i].finished) + len(pool) == k:
            for a in pool:
                out[a].add(i)
    return out


def _rounds(open_: list[Attempt], cands: dict[Attempt, list[int]], history: list[dict], credits: dict[int, Credit]) -> dict[int, list[Attempt]]:
    """Claim rounds until none claims anything: an attempt one entry alone claims is its; one two claim is nobody's.
    Returns what each entry was credited with so."""
    derived: dict[int, list[Attempt]] = defaultdict(list)
    claims = _proposals(open_, cands, history, credits)
    while claims:
        for a, who in claims.items():
            open_.remove(a)
            if len(who) == 1:
                (i,) = who
                _add(credits[i], a)
                derived[i].append(a)
        claims = _proposals(open_, cands, history, credits)
    return derived


def _refuse(history: list[dict], credits: dict[int, Credit], derived: dict[int, list[Attempt]]) -> None:
    """An entry derived more trials than it counted: its count or the derivation is wrong, so none is credited."""
    for i, got in derived.items():
        k, c = _count(history[i]), credits[i]
        if k is not None and len(c.finished) > k:
            c.refused, c.finished, c.parts = True, [a for a in c.finished if a not in got], [a for a in c.parts if a not in got]


def _eliminate(pending: list[Attempt], history: list[dict], credits: dict[int, Credit]) -> list[Attempt]:
    """Step 3: credit by elimination; returns the attempts left unplaced."""
    cands = {a: [i for i, h in enumerate(history) if _admits(h, a)] for a in pending}
    _refuse(history, credits, _rounds([a for a in pending if cands[a]], cands, history, credits))
    placed = {id(a) for c in credits.values() for a in [*c.finished, *c.parts]}
    return [a for a in pending if id(a) not in placed]


def derive(runs: list[dict], history: list[dict]) -> Derivation:
    """`runs`: dicts with `trial_id` (the run directory), `trial` (its trial id) and the run's meta.json keys; `history`:
    the reproduce.json entries of this report's targets. Each entry's credit, derived from the records alone."""
    found = attempts(runs)
    credits = _credits(history)
    pending, outside, foreign = _by_record(found, history, credits)
    unplaced = _eliminate(pending, history, credits)
    return Derivation(credits, unplaced, outside, foreign, found)


def credited(runs: list[dict], history: list[dict]) -> dict[int, int]:
    """history index -> how many runs that entry finished, as derived (entries credited with none left out)."""
    return {i: len(c.finished) for i, c in derive(runs, history).credits.items() if c.finished}


# --- the lines ----------------------------------------------------------------------------------------------------------
DERIVED = "the commands' --only and dates"


def trained_text(h: dict, c: Credit | None) -> str:
    """', 4 trials trained' for one entry: exact from its ids or its list, marked as derived otherwise, its own count
    where nothing else says which, and 'not recorded' where nothing says anything."""
    n, k = (len(c.finished) if c else 0), _count(h)
    parts = f", {len(c.parts)} more in part" if c and c.parts else ""
    if c is not None and c.how != "old":
        return (f", {n} trials trained" if n else "") + parts
    if n and k is None:
        return f", {n} trials trained (not recorded by the command; derived from {DERIVED}: no other command here could have)" + parts
    if n:
        basis = f"its own count; which trials derived from {DERIVED}" if n == k else \
            f"derived from {DERIVED}; it counted {k}, which others: {NOT_RECORDED}"
        return f", {n} trials trained ({basis})" + parts
    if k:
        return f", {k} trials trained by its own count (which trials: {NOT_RECORDED})" + parts
    return parts if k == 0 else f", trials trained: {NOT_RECORDED}" + parts


def compact(trials: list[str]) -> str:
    """'fig2/halfcheetah/td3/seed0-4, fig2/hopper/ddpg/seed1,3': trial ids, their seeds in runs."""
    groups, other = defaultdict(set), []
    for t in sorted(set(trials)):
        head, sep, tail = t.rpartition("/seed")
        if sep and tail.isdigit():
            groups[head].add(int(tail))
        else:
            other.append(t)
    return ", ".join([f"{head}/seed{_runs_of(sorted(seeds))}" for head, seeds in sorted(groups.items())] + other)


def _runs_of(seeds: list[int]) -> str:
    out, start = [], seeds[0]
    for prev, cur in zip(seeds, [*seeds[1:], None]):
        if cur is None or cur != prev + 1:
            out.append(str(start) if start == prev else f"{start}-{prev}")
            start = cur
    return ",".join(out)


def _span(found: list[Attempt], what: str) -> str:
    """'their last attempts ran 2026-12-17 02:16 to 2026-12-17 08:04 UTC (their meta.json)', from the dates recorded."""
    times = [t for a in found for t in (a.start, a.end) if t is not None]
    if not times:
        return f"their meta.json records no dates of {what}"
    return f"{what} ran {min(times):%Y-%m-%d %H:%M} to {max(times):%Y-%m-%d %H:%M} UTC (their meta.json)"


def _earlier(found: list[Attempt]) -> str:
    resumed = [a for a in found if a.earlier_s > RESUME_S]
    if not resumed:
        return ""
    return (f"; {len(resumed)} of them resumed, with {sum(a.earlier_s for a in resumed) / 60:.1f} min trained in an earlier attempt"
            f" whose sitting is {NOT_RECORDED} (their meta.json: wall time beyond the last attempt's span)")


def _unplaced_lines(d: Derivation) -> list[str]:
    done = [a for a in d.unplaced if a.finishing]
    part = [a for a in d.unplaced if not a.finishing]
    out = []
    if done:
        commits = ", ".join(sorted({a.commit[:7] for a in done}))
        out.append(f"  - {len({a.run for a in done})} trials whose command is {NOT_RECORDED} (no sitting id in their meta.json; no command "
                   f"in reproduce.json lists them or alone could have trained them): {compact([a.trial for a in done])}; "
                   f"{_span(done, 'their last attempts')}, commit {commits}{_earlier(done)}")
    if part:
        out.append(f"  - {len(part)} attempts that trained {compact([a.trial for a in part])} in part, their command {NOT_RECORDED}: "
                   f"{_span(part, 'they')}")
    return out


def _other_lines(d: Derivation) -> list[str]:
    out = []
    by_command = defaultdict(list)
    for a in d.outside:
        by_command[a.command or NOT_RECORDED].append(a)
    for command, found in by_command.items():
        done = sum(a.finishing for a in found)
        out.append(f"  - {done} trials trained and {len(found) - done} attempts in part by no reproduce command (their attempts record"
                   f" no sitting), by `{command}`: {compact([a.trial for a in found])}")
    if d.foreign:
        ids = ", ".join(sorted({str(a.sitting) for a in d.foreign}))
        out.append(f"  - {len({a.run for a in d.foreign})} trials name a sitting that reproduce.json does not list ({ids}): its entry is "
                   f"lost, so its command is {NOT_RECORDED}: {compact([a.trial for a in d.foreign])}")
    return out


def _named(h: dict) -> str:
    end, start = _time(h.get("finished")), _time(h.get("started"))
    return (f"the command finished {end:%Y-%m-%d %H:%M} UTC" if end is not None else
            f"the command started {start:%Y-%m-%d %H:%M} UTC" if start is not None else f"`{h.get('command')}`")


def _resumed_lines(d: Derivation, history: list[dict]) -> list[str]:
    out = []
    for i, c in sorted(d.credits.items()):
        resumed = [a for a in c.finished if a.earlier_s > RESUME_S]
        if resumed:
            out.append(f"  - {len(resumed)} trials of {_named(history[i])} were resumed: {sum(a.earlier_s for a in resumed) / 60:.1f} min "
                       f"of their training ran before, in an attempt whose sitting is {NOT_RECORDED} (their meta.json: wall time beyond "
                       f"the last attempt's span)")
    return out


def _commit_lines(runs: list[dict]) -> list[str]:
    known = lambda v: "?" if v is None else v  # a SIGKILLed attempt could not say where it got to
    out = []
    for r in runs:
        if len(run_commits(r)) > 1:
            steps = [a for a in r.get("attempts") or [] if isinstance(a, dict)]
            parts = ", ".join(f"{str(a.get('commit'))[:7]} (steps {known(a.get('from_step'))}-{known(a.get('to_step'))})" for a in steps)
            out.append(f"  - `{r['trial_id']}` was trained under {len(run_commits(r))} commits, by attempt: {parts}")
    return out


def lines(runs: list[dict], history: list[dict], d: Derivation | None = None) -> list[str]:
    """Report lines after the entries' own: the attempts no entry is credited with (not recorded, outside any reproduce
    command, or naming a lost entry), the resumed runs' unrecorded earlier training, and runs trained under several commits."""
    d = derive(runs, history) if d is None else d
    return [*_unplaced_lines(d), *_other_lines(d), *_resumed_lines(d, history), *_commit_lines(runs)]
