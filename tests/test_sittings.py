"""Which recorded commands trained a report's runs, derived from the runs' attempts and reproduce.json's entries
(harness/report/sittings.py): exact from sitting ids and `trials` lists, derived (and said so) for older records, "not
recorded" where nothing recorded says it, never placed by time; and a `running` entry never shown running unless it is."""

import os
import subprocess
import sys
import time

import pandas as pd

from harness.report import sittings
from harness.report.header import history_lines, jobs_text, resolve_history, resolved_status
from harness.status import host_name

DAY = "2026-01-01T"


def at(hm: str) -> str:
    return f"{DAY}{hm}:00+00:00"


def attempt(start, end, sitting=None, status="finished", **extra):
    """An attempt as issue 33 records it: with a `sitting` key (None: no reproduce command launched it)."""
    return {"commit": "c" * 40, "started": at(start), "ended": at(end) if end else None, "from_step": 0, "to_step": 100,
            "status": status, "host": "h", "pid": 1, "command": "cmd", "sitting": sitting, "slurm_job_id": None, **extra}


def new_run(trial, *attempts, status="finished"):
    return {"trial_id": f"/out/runs/{trial}", "trial": trial, "status": status, "commit": "c" * 40, "attempts": list(attempts)}


def old_run(trial, start, end, wall=None, commit="f244627", **extra):
    """A run recorded before attempts were: its last attempt's dates, its wall time over every attempt."""
    span = (int(end[:2]) * 60 + int(end[3:]) - int(start[:2]) * 60 - int(start[3:])) * 60
    return {"trial_id": f"/out/runs/{trial}", "trial": trial, "started": at(start), "finished": at(end), "commit": commit,
            "wall_time_s": span if wall is None else wall, "status": "finished", **extra}


def entry(command, sitting=None, **fields):
    return {"target": "fig2", "command": f"python -m harness reproduce fig2 {command}", "jobs": 1, **(
        {"sitting": sitting, "host": "h", "pid": 1} if sitting else {}), **fields}


class Rec:
    def __init__(self, meta):
        self.meta = meta


def frame(runs):
    return pd.DataFrame([{"status": r.get("status", "finished"), "run_dir": r["trial_id"], "trial": r["trial"], "record": Rec(r)}
                         for r in runs])


def text(history, runs):
    return "\n".join(history_lines({"history": history}, ("fig2",), frame(runs)))


# --- ids --------------------------------------------------------------------------------------------------------------
def test_attempts_that_name_a_sitting_are_credited_to_exactly_that_entry_whatever_their_dates():
    """Two commands at once (the DeepSea case): B started later, so a time window would give it A's trials. With ids each
    gets exactly the attempts that name it, an attempt dated outside its entry's window included; an attempt in part is a
    part; one launched by a `train` alone (`sitting: null`) and one naming a lost entry are said as such."""
    a, b = "h:1:2026-01-01T10:00:00Z", "h:2:2026-01-01T10:05:00Z"
    history = [entry("--only 'fig2/x/*'", a, started=f"{DAY}10:00:00Z", finished=f"{DAY}11:00:00Z", wall_time_s=3600, status="finished"),
               entry("--only 'fig2/y/*'", b, started=f"{DAY}10:05:00Z", finished=f"{DAY}10:30:00Z", wall_time_s=1500, status="finished")]
    runs = [new_run("fig2/x/seed0", attempt("10:06", "10:20", a)),  # inside B's window, named A
            new_run("fig2/x/seed1", attempt("10:21", "10:29", a)),
            new_run("fig2/x/seed2", attempt("12:00", "12:10", a)),  # after A's recorded end: no date moves it
            new_run("fig2/y/seed0", attempt("10:06", "10:10", b, status="interrupted"), attempt("10:40", "10:50", a)),
            new_run("fig2/y/seed1", attempt("10:06", "10:10", None, command="python -m harness train seed=1")),
            new_run("fig2/y/seed2", attempt("10:06", "10:10", "h:9:gone"))]
    d = sittings.derive(runs, history)
    assert [x.trial for x in d.credits[0].finished] == ["fig2/x/seed0", "fig2/x/seed1", "fig2/x/seed2", "fig2/y/seed0"]
    assert d.credits[1].finished == [] and [x.trial for x in d.credits[1].parts] == ["fig2/y/seed0"]
    assert sittings.credited(runs, history) == {0: 4}
    out = text(history, runs)
    assert "`python -m harness reproduce fig2 --only 'fig2/x/*'`: 60.0 min, 1 parallel, 4 trials trained, finished" in out
    assert "`python -m harness reproduce fig2 --only 'fig2/y/*'`: 25.0 min, 1 parallel, 1 more in part, finished" in out
    assert "1 trials trained and 0 attempts in part by no reproduce command" in out and "`python -m harness train seed=1`" in out
    assert "1 trials name a sitting that reproduce.json does not list (h:9:gone)" in out and "fig2/y/seed2" in out
    assert "derived" not in out and "placed by time" not in out


def test_an_id_less_attempt_is_never_credited_to_an_entry_that_has_a_sitting_id():
    """An entry with a sitting id names every attempt it launched: an old attempt in its window is not its."""
    s = "h:1:2026-01-01T10:00:00Z"
    history = [entry("", s, started=f"{DAY}10:00:00Z", finished=f"{DAY}11:00:00Z", wall_time_s=3600, status="finished")]
    d = sittings.derive([old_run("fig2/x/seed0", "10:10", "10:20")], history)
    assert d.credits[0].finished == [] and [a.trial for a in d.unplaced] == ["fig2/x/seed0"]


# --- a running entry --------------------------------------------------------------------------------------------------
def test_a_running_entry_whose_process_is_dead_is_not_shown_running():
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    here, now = host_name(), time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    base = {"target": "fig2", "status": "running", "wall_time_s": 60, "jobs": 2}
    history = [{**base, "command": "A dead here", "pid": dead.pid, "host": here, "started": now},
               {**base, "command": "B elsewhere", "pid": os.getpid(), "host": "other-node", "started": now},
               {**base, "command": "C no host", "pid": dead.pid, "started": now},
               {**base, "command": "D alive here", "pid": os.getpid(), "host": here, "started": now}]
    assert [resolved_status(h, here) for h in history] == [
        "interrupted", "running, not confirmed: recorded on host other-node, not this one",
        "running, not confirmed: its host is not recorded", "running"]
    out = "\n".join(history_lines({"history": resolve_history(history)}, ("fig2",)))
    assert "`A dead here`: 1.0 min, 2 parallel, trials trained: not recorded, interrupted (wall time as last recorded)" in out
    assert "`B elsewhere`: 1.0 min, 2 parallel, trials trained: not recorded, running, not confirmed: recorded on host other-node" in out
    assert "`C no host`: 1.0 min, 2 parallel, trials trained: not recorded, running, not confirmed: its host is not recorded" in out
    assert "`D alive here`: 1.0 min, 2 parallel, trials trained: not recorded, running (wall time" in out
    assert resolve_history(history[:1], here)[0]["pid"] == dead.pid  # the entry's other facts are kept
    assert out.startswith("- the commands that trained these runs (from `reproduce.json`;")
    sweep = "\n".join(history_lines({"history": resolve_history(history), "record": "beta-hopper-smoke.json"}, ("fig2",)))
    assert sweep.startswith("- the commands that trained these runs (from `beta-hopper-smoke.json`;")  # a sweep's own record
    detached = "\n".join(history_lines({"history": [{**history[3], "status": "detached"}]}, ("fig2",)))
    assert "`D alive here`: 1.0 min, 2 parallel, trials trained: not recorded, detached" in detached  # a Slurm client that let go


# --- older records ----------------------------------------------------------------------------------------------------
def long_history(corrected: bool) -> list[dict]:
    """The committed long budget's fig2 entries of 2026-12-17 (no ids, no dates but finish and wall time); `corrected`:
    with the `trials` list reproduce.json now carries for the ddpg/* entry (it counted 5, seed 4 included)."""
    ddpg = {"trials": [f"fig2/halfcheetah/ddpg/seed{i}" for i in range(4)], "corrected": "see reproduce.json"} if corrected else {}
    return [entry("--jobs 2 --only 'fig2/halfcheetah/multi_td3_n_10/*'", finished="2026-01-01T09:19:46Z", wall_time_s=2044.1, trials_trained=2),
            entry("--jobs 2 --only 'fig2/halfcheetah/ddpg/*'", finished="2026-01-01T11:00:24Z", wall_time_s=5986.6, trials_trained=5, **ddpg),
            entry("--jobs 1 --only fig2/halfcheetah/ddpg/seed4", finished="2026-01-01T11:00:25Z", wall_time_s=3019.2, trials_trained=1)]


LONG = ([old_run(f"fig2/halfcheetah/td3/seed{i}", s, e) for i, (s, e) in enumerate([("02:16", "03:02"), ("02:16", "03:03"),
                                                                                     ("03:02", "03:29"), ("03:03", "03:29"), ("03:29", "03:53")])]
        + [old_run("fig2/halfcheetah/multi_td3_n_10/seed0", "05:24", "06:07", wall=2580 + 1487.3),  # 24.8 min trained before, somewhere
           old_run("fig2/halfcheetah/multi_td3_n_10/seed1", "05:24", "06:24"), old_run("fig2/halfcheetah/multi_td3_n_10/seed2", "06:07", "08:04"),
           old_run("fig2/halfcheetah/multi_td3_n_10/seed3", "08:45", "09:15", wall=1800 + 6052.6),  # resumed by the 09:19 command
           old_run("fig2/halfcheetah/multi_td3_n_10/seed4", "08:46", "09:19", wall=1980 + 4616.1)]
        + [old_run(f"fig2/halfcheetah/ddpg/seed{i}", s, e) for i, (s, e) in enumerate([("09:20", "09:50"), ("09:20", "09:50"),
                                                                                      ("09:50", "10:53"), ("09:50", "10:53"), ("10:10", "11:00")])])


def test_old_records_are_credited_by_their_lists_and_by_derivation_and_the_rest_is_not_recorded():
    """The long tier's 8 runs trained by commands reproduce.json lost belong to no entry (the multi_td3 seeds 0-2 match the
    09:19 command's --only but ended before it began); seeds 3-4 are that command's, as it counted; seed 4 of DDPG is the
    --only seed4 command's once the ddpg/* entry lists the 4 its processes trained. Earlier parts are not placed anywhere."""
    history = long_history(corrected=True)
    d = sittings.derive(LONG, history)
    assert [sorted(a.trial[-5:] for a in d.credits[i].finished) for i in range(3)] == [
        ["seed3", "seed4"], ["seed0", "seed1", "seed2", "seed3"], ["seed4"]]
    assert sorted(a.trial for a in d.unplaced) == [*[f"fig2/halfcheetah/multi_td3_n_10/seed{i}" for i in range(3)],
                                                    *[f"fig2/halfcheetah/td3/seed{i}" for i in range(5)]]
    out = text(history, LONG)
    assert "multi_td3_n_10/*'`: 34.1 min, 1 parallel, 2 trials trained (its own count; which trials derived from the commands' --only and dates)" in out
    assert "ddpg/*'`: 99.8 min, 1 parallel, 4 trials trained, finished 2026-01-01 11:00:24 UTC; its entry corrected in reproduce.json" in out
    assert "ddpg/seed4`: 50.3 min, 1 parallel, 1 trials trained (its own count; which trials derived" in out
    assert ("  - 8 trials whose command is not recorded (no sitting id in their meta.json; no command in reproduce.json lists them or alone "
            "could have trained them): fig2/halfcheetah/multi_td3_n_10/seed0-2, fig2/halfcheetah/td3/seed0-4; their last attempts ran "
            "2026-01-01 02:16 to 2026-01-01 08:04 UTC (their meta.json), commit f244627; 1 of them resumed, with 24.8 min trained in an "
            "earlier attempt whose sitting is not recorded") in out
    assert ("  - 2 trials of the command finished 2026-01-01 09:19 UTC were resumed: 177.8 min of their training ran before, in an attempt "
            "whose sitting is not recorded") in out
    assert "placed by time" not in out and "reconstructed" not in out


def test_two_counts_that_claim_one_run_get_neither_and_a_count_is_never_exceeded():
    """Uncorrected, the ddpg/* entry (counted 5) and the seed4 entry (counted 1) both need DDPG seed 4: neither gets it, so
    it is not recorded, not counted twice. An entry whose derivation exceeds its count is credited with none."""
    d = sittings.derive(LONG, long_history(corrected=False))
    assert len(d.credits[1].finished) == 4 and d.credits[2].finished == []
    assert "fig2/halfcheetah/ddpg/seed4" in [a.trial for a in d.unplaced]
    out = text(long_history(corrected=False), LONG)
    assert "4 trials trained (derived from the commands' --only and dates; it counted 5, which others: not recorded)" in out
    assert "ddpg/seed4`: 50.3 min, 1 parallel, 1 trials trained by its own count (which trials: not recorded)" in out
    over = [entry("", finished="2026-01-01T11:00:00Z", wall_time_s=3600, trials_trained=1)]
    runs = [old_run("fig2/x/seed0", "10:05", "10:20"), old_run("fig2/x/seed1", "10:20", "10:40")]
    d = sittings.derive(runs, over)
    assert d.credits[0].finished == [] and d.credits[0].refused and len(d.unplaced) == 2
    assert ", 1 trials trained by its own count (which trials: not recorded)" in text(over, runs)


def test_overlapping_interrupted_entries_are_credited_by_their_only_not_by_the_latest_window():
    """The DeepSea seed-5 and seed-6 commands ran at once, both interrupted without a word, then each seed's command ran
    again and recorded what it trained. Each is credited with its own seed's other trials (the issue's 18 and 12; the
    latest-starting window had given the seed-6 command seed 5's late trials), and its attempt left in part."""
    history = [entry("--only 'fig2/*/seed5'", started=f"{DAY}15:28:00Z", wall_time_s=810, status="interrupted"),
               entry("--only 'fig2/*/seed6'", started=f"{DAY}15:34:00Z", wall_time_s=420, status="interrupted"),
               entry("--only 'fig2/*/seed5'", started=f"{DAY}16:23:00Z", finished=f"{DAY}16:25:00Z", wall_time_s=120, status="finished",
                     trials=["fig2/c/seed5"]),
               entry("--only 'fig2/*/seed6'", started=f"{DAY}16:26:00Z", finished=f"{DAY}16:38:00Z", wall_time_s=720, status="finished",
                     trials=["fig2/c/seed6"])]
    old = lambda trial, *att: {"trial_id": trial, "trial": trial, "status": "finished", "commit": "c",  # attempts before ids: no `sitting`
                               "attempts": [{"started": at(s), "ended": at(e) if e else None, "status": st, "commit": "c"} for s, e, st in att]}
    runs = [old("fig2/a/seed5", ("15:36", "15:38", "finished")), old("fig2/b/seed5", ("15:38", "15:41", "finished")),  # while both ran
            old("fig2/c/seed5", ("15:41", None, "interrupted"), ("16:23", "16:24", "finished")),
            old("fig2/a/seed6", ("15:35", "15:36", "finished")), old("fig2/b/seed6", ("15:39", "15:40", "finished")),
            old("fig2/c/seed6", ("15:40", None, "interrupted"), ("16:26", "16:27", "finished"))]
    d = sittings.derive(runs, history)
    assert [[a.trial for a in d.credits[i].finished] for i in range(4)] == [
        ["fig2/a/seed5", "fig2/b/seed5"], ["fig2/a/seed6", "fig2/b/seed6"], ["fig2/c/seed5"], ["fig2/c/seed6"]]
    assert [[a.trial for a in d.credits[i].parts] for i in range(2)] == [["fig2/c/seed5"], ["fig2/c/seed6"]]
    assert d.unplaced == []
    assert ("2 trials trained (not recorded by the command; derived from the commands' --only and dates: no other command here could have), "
            "1 more in part, interrupted") in text(history, runs)


def test_an_undated_or_unlisted_old_entry_credits_nothing_and_says_not_recorded():
    """An entry of the flat format (no date, no count) could have trained anything, so nothing is derived for it; an
    entry that recorded a count but whose trials no record names says that count as its own."""
    flat = [{"target": "fig2", "command": "python -m harness reproduce fig2 --budget smoke", "wall_time_s": 600.0, "jobs": 2,
             "finished": None, "trials_trained": None}]
    runs = [old_run("fig2/x/seed0", "10:00", "10:10"), old_run("fig2/x/seed1", "10:00", "10:12", wall=900)]
    out = text(flat, runs)
    assert "`python -m harness reproduce fig2 --budget smoke`: 10.0 min, 2 parallel, trials trained: not recorded" in out
    assert "2 trials whose command is not recorded" in out and "fig2/x/seed0-1" in out
    assert "1 of them resumed, with 3.0 min trained in an earlier attempt whose sitting is not recorded" in out
    undated = [{"trial_id": "/out/runs/fig2/x/seed2", "trial": "fig2/x/seed2", "status": "finished", "commit": "c" * 7}]
    dated = [entry("", finished=f"{DAY}10:30:00Z", wall_time_s=1800)]  # nothing dates the run: no date can exclude it, so no credit
    assert "1 trials whose command is not recorded" in text(dated, undated) and "their meta.json records no dates" in text(dated, undated)
    two = [entry("a", finished=f"{DAY}10:30:00Z", wall_time_s=1800), entry("b", finished=f"{DAY}10:31:00Z", wall_time_s=1860)]
    out = text(two, runs)  # both could have trained both, neither counted: nothing is derived for either
    assert out.count(", trials trained: not recorded") == 2 and "2 trials whose command is not recorded" in out
    counted = [{**two[0], "trials_trained": 2}, two[1]]  # a's own count says it trained both: that is derived, and said so
    out = text(counted, runs)
    assert "fig2 a`: 30.0 min, 1 parallel, 2 trials trained (its own count; which trials derived from the commands' --only and dates)" in out
    assert "fig2 b`: 31.0 min, 1 parallel, trials trained: not recorded" in out and "whose command is not recorded" not in out


def test_a_command_that_lists_its_trials_is_credited_with_those_alone():
    """Two identical commands 2 s apart: the first trained the trial, the second waited for it and found it finished;
    each recorded the trials its own processes trained, so the second is credited with none."""
    runs = [old_run("fig2/x/seed0", "10:00", "10:10")]
    history = [entry("a", started=f"{DAY}09:59:58Z", finished=f"{DAY}10:10:01Z", wall_time_s=603, trials=["fig2/x/seed0"]),
               entry("b", started=f"{DAY}10:00:00Z", finished=f"{DAY}10:10:02Z", wall_time_s=602, trials=[])]
    assert sittings.credited(runs, history) == {0: 1}
    out = text(history, runs)
    assert "fig2 a`: 10.1 min, 1 parallel, 1 trials trained, finished" in out and "fig2 b`: 10.0 min, 1 parallel, finished" in out


def test_copies_are_not_credited_and_only_globs_select():
    assert sittings.only_patterns("python -m harness reproduce fig2 --only 'a/*' --only=b/c --jobs 2") == ["b/c", "a/*"]
    assert sittings.only_patterns("reproduce fig2 --only 'unclosed") is None
    history = [entry("--only 'fig2/x/*'", finished=f"{DAY}11:00:00Z", wall_time_s=3600)]
    runs = [old_run("fig2/x/seed0", "10:10", "10:20"), old_run("fig2/y/seed0", "10:10", "10:20"),
            old_run("fig2/x/seed1", "10:10", "10:20", copied_from="/out/runs/fig2/x/seed0")]
    d = sittings.derive(runs, history)
    assert [a.trial for a in d.credits[0].finished] == ["fig2/x/seed0"] and [a.trial for a in d.unplaced] == ["fig2/y/seed0"]


def test_compact_lists_seeds_in_runs():
    assert sittings.compact(["e/v/seed0", "e/v/seed1", "e/v/seed2", "e/v/seed4", "e/w/seed3", "odd"]) == "e/v/seed0-2,4, e/w/seed3, odd"


def test_a_run_trained_under_several_commits_lists_each_attempt_and_unknown_steps_say_so():
    attempts = [{"commit": "a" * 40, "from_step": 0, "to_step": 600, "status": "interrupted"},
                {"commit": "a" * 40, "from_step": 400, "status": "interrupted"},  # SIGKILL: it could not say where it got to
                {"commit": "c" * 40, "from_step": 800, "to_step": 1200, "status": "finished"}]
    runs = [old_run("m0", "10:00", "10:10", commit="c" * 40, attempts=attempts)]
    lines = [x for x in sittings.lines(runs, []) if "commits" in x]
    assert lines == ["  - `/out/runs/m0` was trained under 2 commits, by attempt: aaaaaaa (steps 0-600), aaaaaaa (steps 400-?), ccccccc (steps 800-1200)"]
    assert [x for x in sittings.lines([old_run("m0", "10:00", "10:10", commit="a" * 40, attempts=attempts[:2])], []) if "commits" in x] == []


def test_the_parallel_jobs_named_are_those_of_the_commands_that_trained_the_runs():
    history = [{**h, "jobs": j} for h, j in zip(long_history(corrected=True), (2, 2, 1))]
    assert jobs_text({"jobs": 1, "history": history}, ("fig2",)) == "1 or 2 parallel trials (by command, below)"
    assert jobs_text({"jobs": 1, "history": history[:2]}, ("fig2",)) == "2 parallel trials"  # not the last command's --jobs
    assert jobs_text({"jobs": 3, "history": []}, ("fig2",)) == "3 parallel trials"
