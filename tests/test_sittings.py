"""Sittings that reproduce.json lost, reconstructed from the runs' meta.json timestamps."""

from harness.report import sittings


def run(tid, start, end, commit="aaaaaaa1", wall=None, **extra):
    day = "2026-01-01T"
    s, e = f"{day}{start}:00+00:00", f"{day}{end}:00+00:00"
    span = (int(end[:2]) * 60 + int(end[3:])) * 60 - (int(start[:2]) * 60 + int(start[3:])) * 60
    return {"trial_id": tid, "started": s, "finished": e, "commit": commit, "wall_time_s": span if wall is None else wall,
            "status": "finished", **extra}


RUNS = [run("a0", "10:00", "10:10"), run("a1", "10:00", "10:12"), run("a2", "10:10", "10:20"),  # one sitting, 2 jobs
        run("b0", "12:00", "12:30", commit="bbbbbbb2"), run("b1", "12:00", "12:31", commit="bbbbbbb2"),  # another, 2 h later
        run("c0", "12:32", "12:40", commit="ccccccc3"),  # right after, but another commit: another invocation
        run("copy", "10:00", "10:10", copied_from="a0")]  # a copy was not trained here


def test_sittings_split_on_gaps_and_commits_and_skip_copies():
    found = sittings.sittings(RUNS)
    assert [s.runs for s in found] == [["a0", "a1", "a2"], ["b0", "b1"], ["c0"]]
    assert [s.commits for s in found] == [["aaaaaaa1"], ["bbbbbbb2"], ["ccccccc3"]]
    assert found[0].span_s == 20 * 60


def test_a_dated_command_covers_its_sitting_and_the_rest_are_reconstructed():
    history = [{"command": "reproduce fig2", "finished": "2026-01-01T12:31:30Z", "wall_time_s": 32 * 60}]
    left = sittings.unrecorded(RUNS, history)
    assert [s.runs for s in left] == [["a0", "a1", "a2"], ["c0"]]
    text = "\n".join(sittings.lines(RUNS, history))
    assert "2026-01-01 10:00 to 10:20 UTC (20.0 min), 3 trials trained, commit aaaaaaa" in text
    assert "12:32 to 12:40 UTC" in text and "12:00" not in text


def test_an_undated_command_covers_the_one_sitting_its_wall_time_matches():
    history = [{"command": "reproduce fig2", "finished": None, "wall_time_s": 20 * 60 + 10}]
    assert [s.runs for s in sittings.unrecorded(RUNS, history)] == [["b0", "b1"], ["c0"]]
    # a wall time that fits no sitting (or two) covers none
    assert len(sittings.unrecorded(RUNS, [{"finished": None, "wall_time_s": 55 * 60}])) == 3


def test_resumed_runs_report_the_training_of_an_earlier_undated_attempt():
    runs = [run("r0", "10:00", "10:10", wall=600 + 150), run("r1", "10:00", "10:10")]
    history = [{"command": "reproduce explore", "finished": "2026-01-01T10:10:00Z", "wall_time_s": 600}]
    assert sittings.unrecorded(runs, history) == []
    (line,) = sittings.lines(runs, history)
    assert "1 trials of the command finished 2026-01-01 10:10 UTC were resumed: 2.5 min" in line
    assert sittings.lines([run("r1", "10:00", "10:10")], history) == []


def test_history_lines_say_how_a_command_ended_and_add_the_lost_sittings():
    import subprocess
    import sys

    import pandas as pd

    from harness.report.header import history_lines, resolve_history

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    history = [{"command": "reproduce fig2 A", "target": "fig2", "finished": "2026-01-01T12:31:30Z", "wall_time_s": 32 * 60, "jobs": 2},
               {"command": "reproduce fig2 B", "target": "fig2", "status": "running", "pid": dead.pid, "wall_time_s": 60, "jobs": 2},
               {"command": "reproduce fig3 C", "target": "fig3", "finished": "2026-01-01T10:20:00Z", "wall_time_s": 1200}]

    class Rec:
        def __init__(self, meta):
            self.meta = meta

    trials = pd.DataFrame([{"status": "finished", "run_dir": r["trial_id"], "record": Rec(r)} for r in RUNS])
    text = "\n".join(history_lines({"history": resolve_history(history)}, ("fig2",), trials))
    # credited from the runs' meta.json: b0 and b1 ran within A's window (it recorded no count of its own)
    assert "`reproduce fig2 A`: 32.0 min, 2 parallel, 2 trials trained, finished 2026-01-01 12:31:30 UTC" in text
    assert "`reproduce fig2 B`: 1.0 min, 2 parallel, interrupted" in text  # 'running' with a dead pid is not running
    assert "fig3 C" not in text
    # fig3's command is not this report's: the 10:00 sitting is lost for fig2, and so is the 12:32 one
    assert text.count("reconstructed from the runs' meta.json") == 2


def test_a_run_trained_under_several_commits_lists_each_attempt_and_unknown_steps_say_so():
    attempts = [{"commit": "a" * 40, "from_step": 0, "to_step": 600, "status": "interrupted"},
                {"commit": "a" * 40, "from_step": 400, "status": "interrupted"},  # SIGKILL: it could not say where it got to
                {"commit": "c" * 40, "from_step": 800, "to_step": 1200, "status": "finished"}]
    runs = [run("m0", "10:00", "10:10", commit="c" * 40, attempts=attempts), run("m1", "10:00", "10:10")]
    history = [{"command": "reproduce fig2", "finished": "2026-01-01T10:10:00Z", "wall_time_s": 600}]
    (line,) = sittings.lines(runs, history)
    assert line == "  - `m0` was trained under 2 commits, by attempt: aaaaaaa (steps 0-600), aaaaaaa (steps 400-?), ccccccc (steps 800-1200)"
    one_commit = [run("m0", "10:00", "10:10", commit="a" * 40, attempts=attempts[:2])]
    assert sittings.lines(one_commit, history) == []  # resumed under the same commit: nothing to add


def long_run(tid, start, end, wall, pid):
    """A run recorded before attempts were (the committed long budget's): one dated attempt, its wall time over all."""
    day = "2026-12-17T"
    return {"trial_id": tid, "started": f"{day}{start}+00:00", "finished": f"{day}{end}+00:00", "commit": "f244627", "pid": pid,
            "wall_time_s": wall, "status": "finished"}


# The committed long budget's fig2 runs and commands: TD3 and Multi-TD3 seeds 0-2 trained by commands reproduce.json lost,
# Multi-TD3 seeds 3-4 resumed by A, DDPG seeds 0-3 trained by B while C trained seed 4 (B waited for it, then counted it).
LONG = [long_run(f"td3/{i}", s, e, w, 2655) for i, (s, e, w) in enumerate([
            ("02:16:53", "03:02:57", 2761.8), ("02:16:53", "03:03:25", 2790.2), ("03:02:57", "03:29:11", 1574.4),
            ("03:03:25", "03:29:59", 1593.5), ("03:29:11", "03:53:13", 1442.1)])] + \
       [long_run(f"multi/{i}", s, e, w, 4031) for i, (s, e, w) in enumerate([
            ("05:24:18", "06:07:47", 4096.3), ("05:24:18", "06:24:21", 3626.6), ("06:07:47", "08:04:39", 7011.9),
            ("08:45:44", "09:15:50", 7858.6), ("08:45:45", "09:19:46", 6657.1)])] + \
       [long_run(f"ddpg/{i}", s, e, w, 16239) for i, (s, e, w) in enumerate([
            ("09:20:16", "09:50:50", 1831.8), ("09:20:16", "09:50:16", 1798.2), ("09:50:17", "10:53:38", 3776.0),
            ("09:50:50", "10:53:50", 3754.4), ("10:09:49", "11:00:24", 3004.8)])]
LONG_HISTORY = [{"command": "multi", "target": "fig2", "finished": "2026-12-17T09:19:46Z", "jobs": 2, "trials_trained": 2, "wall_time_s": 2044.1},
                {"command": "ddpg", "target": "fig2", "finished": "2026-12-17T11:00:24Z", "jobs": 2, "trials_trained": 5, "wall_time_s": 5986.6},
                {"command": "ddpg seed4", "target": "fig2", "finished": "2026-12-17T11:00:25Z", "jobs": 1, "trials_trained": 1, "wall_time_s": 3019.2}]


def test_each_run_is_credited_to_the_command_that_trained_it_not_to_one_that_waited_for_it():
    assert sittings.credited(LONG, LONG_HISTORY) == {0: 2, 1: 4, 2: 1}  # B recorded 5: it counted seed 4, trained by C
    rec = sittings.reconstruct(LONG, LONG_HISTORY)
    assert [sorted(s.runs) for s in rec.recorded] == [["multi/3", "multi/4"], ["ddpg/0", "ddpg/1", "ddpg/2", "ddpg/3"], ["ddpg/4"]]


def test_resumed_minutes_go_with_the_command_that_resumed_them_and_the_sitting_that_ran_them():
    text = "\n".join(sittings.lines(LONG, LONG_HISTORY))
    # multi/3 and multi/4 were resumed by A (09:19), not by the 11:00 command; their 177.8 earlier minutes fit, by time,
    # the lost 05:24 sitting, which trained them in part; multi/0's 24.8 earlier minutes fit the 02:16 sitting
    assert ("2 trials of the command finished 2026-12-17 09:19 UTC were resumed: 177.8 min of their training ran in an earlier sitting "
            "listed here (placed by time; reconstructed from their meta.json") in text
    assert "11:00 UTC were resumed" not in text
    assert ("02:16 to 03:53 UTC (96.3 min), 5 trials trained and 1 more in part (24.8 min of trials resumed later; placed by time), "
            "commit f244627") in text
    assert ("05:24 to 08:04 UTC (160.3 min), 3 trials trained and 2 more in part (177.8 min of trials resumed later; placed by time), "
            "commit f244627; 1 of them resumed, with 24.8 min trained in an earlier sitting listed here (placed by time)") in text


def test_the_parallel_jobs_named_are_those_of_the_commands_that_trained_the_runs():
    from harness.report.header import jobs_text

    assert jobs_text({"jobs": 1, "history": LONG_HISTORY}, ("fig2",)) == "1 or 2 parallel trials (by command, below)"
    assert jobs_text({"jobs": 1, "history": LONG_HISTORY[:2]}, ("fig2",)) == "2 parallel trials"  # not the last command's --jobs
    assert jobs_text({"jobs": 3, "history": []}, ("fig2",)) == "3 parallel trials"


def test_a_command_that_lists_its_trials_is_credited_with_those_alone():
    """Two identical commands 2 s apart: the first trained the trial, the second waited for it and found it finished;
    each recorded the trials its own processes trained, so the second is credited with none."""
    runs = [run("t0", "10:00", "10:10")]
    history = [{"command": "a", "started": "2026-01-01T09:59:58Z", "finished": "2026-01-01T10:10:01Z", "wall_time_s": 603, "trials": ["t0"]},
               {"command": "b", "started": "2026-01-01T10:00:00Z", "finished": "2026-01-01T10:10:02Z", "wall_time_s": 602, "trials": []}]
    assert sittings.credited(runs, history) == {0: 1}
    from harness.report.header import history_lines

    text = "\n".join(history_lines({"history": [{**h, "target": "fig2", "jobs": 1} for h in history]}, ("fig2",)))
    assert "`a`: 10.1 min, 1 parallel, 1 trials trained" in text and "`b`: 10.0 min, 1 parallel, finished" in text
