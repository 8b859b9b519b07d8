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

    from harness.report import _history_lines

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    history = [{"command": "reproduce fig2 A", "target": "fig2", "finished": "2026-01-01T12:31:30Z", "wall_time_s": 32 * 60, "jobs": 2},
               {"command": "reproduce fig2 B", "target": "fig2", "status": "running", "pid": dead.pid, "wall_time_s": 60, "jobs": 2},
               {"command": "reproduce fig3 C", "target": "fig3", "finished": "2026-01-01T10:20:00Z", "wall_time_s": 1200}]

    class Rec:
        def __init__(self, meta):
            self.meta = meta

    trials = pd.DataFrame([{"status": "finished", "run_dir": r["trial_id"], "record": Rec(r)} for r in RUNS])
    text = "\n".join(_history_lines({"history": history}, ("fig2",), trials))
    assert "`reproduce fig2 A`: 32.0 min, 2 parallel, finished 2026-01-01 12:31:30 UTC" in text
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
