"""`harness.records`: a run directory read once and checked. Each case that a report once counted in silence (a NaN row,
a cut metrics.csv, a hand-edited config.yaml, a cut meta.json, a file changed after the manifest) is flagged, named, and
listed by the report under "Runs not counted"; a whole run is counted."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from harness import report
from harness.records import load_record
from harness.rundir import SEAL, backfill_manifest
from tests.specs_cache import expand  # composed once per session: the set-up, not the thing tested

REPO = Path(__file__).resolve().parents[1]
SMALL = ["algo.hidden=[16,16]", "algo.buffer_size=2000", "eval_episodes=1"]


def _synthetic_fig2(out: Path, seeds: int = 5):
    """fig2's smoke trials as finished runs written by hand (steps 0..300 every 100; TD3 at 200, DDPG at 100)."""
    specs = expand(["fig2"], "smoke", out, seeds=seeds)
    rng = np.random.default_rng(0)
    for s in specs:
        s.run_dir.mkdir(parents=True)
        level = {"TD3": 200.0, "DDPG": 100.0}.get(s.variant, 150.0) + rng.normal()
        steps = list(range(0, int(s.config["total_steps"]) + 1, int(s.config["eval_every"])))
        pd.DataFrame({"step": steps, "mean_return": [0.0] + [level] * (len(steps) - 1), "std_return": 0.0}).to_csv(
            s.run_dir / "evaluations.csv", index=False)
        (s.run_dir / "metrics.csv").write_text("step,critic_loss\n50,1.0\n100,\n")
        (s.run_dir / "config.yaml").write_text(yaml.safe_dump(s.config))
        (s.run_dir / "meta.json").write_text(json.dumps({"status": "finished", "commit": "abc", "wall_time_s": 1.0}))
        backfill_manifest(s.run_dir)  # sealed, as the trainer seals a finished run
    return specs


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """A real finished smoke run (fig2's first trial, tiny networks) and its spec: written by the trainer, with a manifest."""
    from harness.train import run_trial  # here, not at the top: the rendering test imports this module without torch

    out = tmp_path_factory.mktemp("records") / "out"
    spec = expand(["fig2"], "smoke", out, extra=SMALL)[0]
    run_trial(spec.config)
    return spec


@pytest.fixture
def copy_of(smoke_run, tmp_path):
    """A copy of the smoke run in tmp_path, and the trial config it must match."""
    run_dir = tmp_path / "run"
    shutil.copytree(smoke_run.run_dir, run_dir)
    return run_dir, smoke_run.config


def test_a_whole_run_is_counted_with_its_config_fields(copy_of):
    run_dir, cfg = copy_of
    rec = load_record(run_dir, cfg)
    assert rec.problems == [] and rec.counted and rec.status == "finished" and "manifest" in rec.meta
    assert (rec.algo, rec.n_heads, rec.beta, rec.seed, rec.total_steps) == (cfg["algo"]["name"], cfg["algo"].get("n_heads", 1),
                                                                            cfg["algo"].get("beta"), 0, 300)
    assert rec.env_id == cfg["env"]["id"] and rec.evaluations.step.tolist() == [0, 100, 200, 300]
    assert rec.metrics is not None and len(rec.metrics)


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_a_nan_in_one_evaluation_flags_the_run_and_the_report_lists_it(tmp_path):
    """Once skipped: the score came from the other evaluations. Now the run is not counted, and named with its line."""
    specs = _synthetic_fig2(tmp_path)
    bad = next(s for s in specs if s.variant == "TD3" and s.seed == 2)
    ev = bad.run_dir / "evaluations.csv"
    lines = ev.read_text().splitlines()
    lines[3] = "200,nan,0.0"
    ev.write_text("\n".join(lines) + "\n")
    assert "evaluations.csv: sha256 differs" in load_record(bad.run_dir, bad.config).problems[0]  # the seal sees it first
    _resealed(bad.run_dir)  # a nan sealed with the run: the value check names it on its own
    rec = load_record(bad.run_dir, bad.config)
    assert not rec.counted and rec.flagged and rec.problems == [
        "evaluations.csv: mean_return is nan on line 4 (1 row(s) not finite)"]
    _, trials = report.load_trials(specs)
    row = trials[(trials.variant == "TD3") & (trials.seed == 2)].iloc[0]
    assert row.status == "not counted" and np.isnan(row.final_return) and "mean_return is nan on line 4" in row.error
    text = report.fig2_report(specs, "smoke", tmp_path, {"command": "test"}).read_text()
    assert "- trials: 20 (19 finished, 0 failed, 0 missing, 1 not counted: see \"Runs not counted\")" in text
    section = text[text.index("## Runs not counted"):]
    assert f"| `{bad.run_dir}` | not counted | evaluations.csv: mean_return is nan on line 4" in section
    assert "| hopper | TD3 | 4 / 0 |" in text  # 4 TD3 runs counted, not 5
    clean = _synthetic_fig2(tmp_path / "clean")
    assert "Runs not counted" not in report.fig2_report(clean, "smoke", tmp_path / "clean", {"command": "test"}).read_text()


def _step(lines: list[str], i: int, step: int) -> list[str]:
    return [*lines[:i], f"{step}," + lines[i].split(",", 1)[1], *lines[i + 1:]]


@pytest.mark.parametrize("edit,problem", [
    (lambda lines: lines, None),  # the control: the file as written is counted
    (lambda lines: _step(lines, 3, 150)[:3] + _step(lines, 3, 100)[3:4] + lines[4:], "steps 0, 100, 100, 300: expected whole numbers"),
    (lambda lines: _step(lines, 1, 50), "steps 50, 100, 200, 300: expected whole numbers from 0"),
    (lambda lines: lines[:-1], "ends at step 200, not at total_steps=300"),
    (lambda lines: [lines[0] + ",extra", *(x + ",1" for x in lines[1:])], "columns step,mean_return,std_return,extra, expected"),
    (lambda lines: [*lines[:2], lines[2].replace(",", ",inf,", 1).rsplit(",", 1)[0], *lines[3:]], "mean_return is inf on line 3"),
])
def test_evaluations_are_read_strictly(copy_of, edit, problem):
    run_dir, cfg = copy_of
    path = run_dir / "evaluations.csv"
    path.write_text("\n".join(edit(path.read_text().splitlines())) + "\n")
    rec = load_record(run_dir, cfg)
    if problem is None:
        assert rec.counted, rec.problems
        return
    assert not rec.counted and any(p.startswith("evaluations.csv: ") and problem in p for p in rec.problems), rec.problems


def test_an_evaluations_csv_cut_mid_line_is_named(copy_of):
    run_dir, cfg = copy_of
    path = run_dir / "evaluations.csv"
    path.write_text(path.read_text()[:-3])
    assert "evaluations.csv: does not end with a newline (cut mid-line?)" in load_record(run_dir, cfg).problems


def test_a_row_with_a_missing_field_is_named(copy_of):
    run_dir, cfg = copy_of
    path = run_dir / "evaluations.csv"
    lines = path.read_text().splitlines()
    lines[2] = ",".join(lines[2].split(",")[:2])  # step 100 without its std_return
    path.write_text("\n".join(lines) + "\n")
    rec = load_record(run_dir, cfg)
    assert not rec.counted and "evaluations.csv: line 3 has 2 field(s), the header 3 (a row cut or edited?)" in rec.problems


def _resealed(run_dir: Path) -> None:
    """As if the edit had been sealed with the run (the manifest and seal recomputed from the files as they are now): each
    file check is then seen on its own, past the seal."""
    meta = json.loads((run_dir / "meta.json").read_text())
    del meta["manifest"], meta[SEAL]
    (run_dir / "meta.json").write_text(json.dumps(meta))
    backfill_manifest(run_dir)


def test_a_metrics_csv_cut_mid_line_is_not_a_finished_run(copy_of):
    run_dir, cfg = copy_of
    path = run_dir / "metrics.csv"
    text = path.read_text()
    path.write_text(text[: len(text) - 7])  # cut inside the last row
    rec = load_record(run_dir, cfg)
    assert rec.status == "altered" and "metrics.csv: sha256 differs from the manifest in meta.json (edited after the run finished?)" in rec.problems
    _resealed(run_dir)
    rec = load_record(run_dir, cfg)
    assert rec.status == "finished" and not rec.counted and rec.problems == ["metrics.csv: does not end with a newline (cut mid-line?)"]


def test_a_hand_edited_config_is_another_run_not_this_trial(copy_of, tmp_path):
    run_dir, cfg = copy_of
    stored = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert stored["algo"]["tau"] != 0.5
    tau = stored["algo"]["tau"]
    stored["algo"]["tau"] = 0.5
    (run_dir / "config.yaml").write_text(yaml.safe_dump(stored, sort_keys=False))
    edited = f"config.yaml: another config than the trial's: algo.tau=0.5 (the trial's: {tau!r}) (edited, or another run?)"
    altered = "config.yaml: sha256 differs from the manifest in meta.json (edited after the run finished?)"
    rec = load_record(run_dir, cfg)
    assert not rec.counted and rec.status == "altered" and rec.problems == [edited, altered]
    _resealed(run_dir)
    assert load_record(run_dir, cfg).problems == [edited]  # an edit sealed again: the trial's config still tells
    assert load_record(run_dir).problems == []  # without a trial to compare with, a config is only read


def test_a_config_without_a_key_the_trial_has_is_named_as_older_not_counted(copy_of):
    # A run trained before the harness had a key (DBDDPG's confidence_rule, say) is another config than today's trial.
    run_dir, cfg = copy_of
    stored = yaml.safe_load((run_dir / "config.yaml").read_text())
    tau = stored["algo"].pop("tau")
    (run_dir / "config.yaml").write_text(yaml.safe_dump(stored, sort_keys=False))
    _resealed(run_dir)
    rec = load_record(run_dir, cfg)
    assert not rec.counted
    assert rec.problems == [f"config.yaml: another config than the trial's: no algo.tau (the trial's: {tau!r}) "
                            "(written before the harness had that key, edited, or another run?)"]


def test_a_cut_meta_json_is_named_and_the_report_renders(tmp_path):
    specs = _synthetic_fig2(tmp_path)
    bad = specs[0]
    meta = bad.run_dir / "meta.json"
    meta.write_text(meta.read_text()[:20])
    rec = load_record(bad.run_dir, bad.config)
    assert rec.status == "unreadable" and not rec.counted
    assert rec.problems and rec.problems[0].startswith("meta.json: unreadable (JSONDecodeError: ")
    text = report.fig2_report(specs, "smoke", tmp_path, {"command": "test"}).read_text()
    assert f"| `{bad.run_dir}` | unreadable | meta.json: unreadable" in text


def test_a_file_changed_after_the_manifest_makes_the_run_altered(copy_of, tmp_path):
    """The same bytes count (the control); one evaluation rewritten to another valid number does not, and is named."""
    run_dir, cfg = copy_of
    assert load_record(run_dir, cfg).counted
    path = run_dir / "evaluations.csv"
    lines = path.read_text().splitlines()
    step, mean, std = lines[-1].split(",")
    lines[-1] = f"{step},{float(mean) + 1.0},{std}"  # still whole, finite, reaching total_steps: only the manifest can tell
    path.write_text("\n".join(lines) + "\n")
    rec = load_record(run_dir, cfg)
    assert rec.status == "altered" and rec.flagged and not rec.counted
    assert rec.problems == ["evaluations.csv: sha256 differs from the manifest in meta.json (edited after the run finished?)"]


def test_an_altered_run_is_listed_by_the_report(tmp_path):
    specs = _synthetic_fig2(tmp_path)
    (specs[1].run_dir / "metrics.csv").write_text("step,critic_loss\n50,2.0\n100,\n")
    _, trials = report.load_trials(specs)
    assert trials.status.tolist().count("altered") == 1 and trials.status.tolist().count("finished") == len(specs) - 1
    assert "metrics.csv: sha256 differs" in report.failures_section(trials)


def test_an_altered_meta_json_lends_the_header_neither_its_wall_time_nor_its_commit(tmp_path):
    """A run whose meta.json fields were edited (its seal broken) is not counted, and the header's training time and
    commits are those of the runs whose records hold: an edited wall_time_s or commit shows nowhere."""
    from harness.report import header

    specs = _synthetic_fig2(tmp_path)
    meta_path = specs[1].run_dir / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "wall_time_s": 3600.0 * 1000, "commit": "deadbeef"}))
    _, trials = report.load_trials(specs)
    assert trials.status.tolist().count("altered") == 1
    time_line = header.trial_lines(trials, "trials")[1]
    assert time_line.startswith(f"- training wall time: {(len(specs) - 1) * 1.0 / 3600:.2f} h") and "1 altered run(s)" in time_line
    assert "deadbeef" not in header.run_commits_of(trials) and "abc" in header.run_commits_of(trials)


def test_running_with_a_dead_pid_is_interrupted(copy_of):
    run_dir, cfg = copy_of
    meta = json.loads((run_dir / "meta.json").read_text())
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True)
    meta.update(status="running", pid=int(proc.stdout))  # a process that has exited: killed without a word
    for key in ("host", "seal", "manifest"):  # a running run's meta.json holds neither seal nor manifest (a sealed one edited is altered)
        meta.pop(key, None)
    (run_dir / "meta.json").write_text(json.dumps(meta))
    rec = load_record(run_dir, cfg)
    assert rec.status == "interrupted" and not rec.counted


def test_fig3_reads_n_and_beta_from_the_runs_configs(tmp_path):
    """Display labels that disagree with the configs do not move a number: N and beta come from the runs' config.yaml.
    The beta labels are swapped (beta=0's runs score 10, beta=1e-6's 50, by config) and a second Multi-TD3 variant is
    labelled N=9 while its config says N=4: the table and the claims follow the configs."""
    specs = expand(["fig3"], "smoke", tmp_path, seeds=5)
    n = [s for s in specs if s.experiment == "fig3_n"]
    n += [dataclasses.replace(s, trial_id=s.trial_id + "_n4", variant="Multi-TD3 (N=9)",
                              config={**s.config, "run_dir": str(s.run_dir) + "_n4", "algo": {**s.config["algo"], "n_heads": 4}})
          for s in n if s.config["algo"]["name"] == "multi_td3"]
    beta = [s for s in specs if s.experiment == "fig3_beta"]
    for s in [*n, *beta]:
        s.run_dir.mkdir(parents=True, exist_ok=True)
        algo = s.config["algo"]
        level = {0.0: 10.0, 1e-6: 50.0}[algo["beta"]] if s.experiment == "fig3_beta" else 100.0 * algo["n_heads"] + s.seed
        pd.DataFrame({"step": range(0, 301, 100), "mean_return": level, "std_return": 0.0}).to_csv(s.run_dir / "evaluations.csv", index=False)
        (s.run_dir / "metrics.csv").write_text("step\n")
        (s.run_dir / "config.yaml").write_text(yaml.safe_dump(s.config))
        (s.run_dir / "meta.json").write_text(json.dumps({"status": "finished", "commit": "abc", "wall_time_s": 1.0}))
        backfill_manifest(s.run_dir)
    for s in beta:
        s.variant = {"beta=0": "beta=1e-06", "beta=1e-06": "beta=0"}[s.variant]
    text = report.fig3_report(n, beta, "smoke", tmp_path, {"command": "test"}).read_text()
    assert "| 0 | 5 / 0 | 10.0 |" in text and "| 1e-06 | 5 / 0 | 50.0 |" in text
    claim = next(x for x in text.splitlines() if x.startswith("- (4) return grows with N"))
    assert "P(N=4 > N=2) = 1.00" in claim and "N=9" not in claim, claim


RENDER = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    from harness import report
    from harness.runner import TrialSpec
    out = Path(sys.argv[1])
    specs = [TrialSpec(**d) for d in json.loads((out / "specs.json").read_text())]
    report.fig2_report(specs, "smoke", out, {"command": "test"})
    report.fig3_report([], [], "smoke", out, {"command": "test"})
    print("heavy:", ",".join(sorted(m for m in ("torch", "gymnasium") if m in sys.modules)) or "none")
""")


def test_rendering_a_report_imports_neither_torch_nor_gymnasium(tmp_path):
    """The runs and their trial specs are made here; a fresh process renders fig2 and fig3 from them alone."""
    out = tmp_path / "out"
    specs = _synthetic_fig2(out)
    (out / "specs.json").write_text(json.dumps([dataclasses.asdict(s) for s in specs]))
    proc = subprocess.run([sys.executable, "-c", RENDER, str(out)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "## Final return" in (out / "fig2.md").read_text()
    assert proc.stdout.strip().splitlines()[-1] == "heavy: none"


def test_a_sweep_report_reads_n_from_the_runs_and_lists_a_run_trained_with_another(tmp_path):
    """A study whose trial says N = 2 while its run's config.yaml says N = 3 (an override of the swept key): that trial is
    not counted and its run is listed; the trial whose run agrees is the best."""
    import optuna

    from sweeps.report import write_report
    from sweeps.study import SweepSettings

    specs = _synthetic_fig2(tmp_path / "runs", seeds=1)
    multi = next(s for s in specs if s.config["algo"]["name"] == "multi_td3")
    dirs = {}
    for n, stored in ((1, 1), (2, 3)):
        d = tmp_path / f"n{n}"
        shutil.copytree(multi.run_dir, d)
        cfg = yaml.safe_load((d / "config.yaml").read_text())
        cfg["algo"]["n_heads"] = stored
        (d / "config.yaml").write_text(yaml.safe_dump(cfg))
        _resealed(d)  # a whole, sealed run: only its N differs from its trial's
        dirs[n] = str(d)
    study = optuna.create_study(direction="maximize")
    dist = optuna.distributions.CategoricalDistribution([1, 2, 5, 10, 20])
    for n, value in ((1, 10.0), (2, 99.0)):
        study.add_trial(optuna.trial.create_trial(params={"n_heads": n}, distributions={"n_heads": dist}, value=value,
                                                  user_attrs={"n_heads": n, "seed_values": [value], "run_dirs": [dirs[n]]}))
    settings = SweepSettings(sweep="n", budget="smoke", env="hopper", trials=2, seeds=1, storage="sqlite:///x.db", study_name="t",
                             studies_dir=str(tmp_path))
    text = write_report(study, settings, tmp_path, {"command": "test"}).read_text()
    assert "Best n_heads = **1** with objective **10.0**" in text  # not trial #1's 99.0: its run has N = 3
    assert f"- `{dirs[2]}` (trial #1): config.yaml: algo.n_heads=3, but the study's trial #1 is n_heads=2" in text
    assert "| 1 | 2 | n/a | 99.0 | not_counted |" in text


def test_the_dbddpg_reconstruction_note_is_where_dbddpg_is(tmp_path):
    specs = _synthetic_fig2(tmp_path)
    assert "DBDDPG is a reconstruction" in report.fig2_report(specs, "smoke", tmp_path, {"command": "t"}).read_text()
    without = [s for s in specs if s.config["algo"]["name"] != "dbddpg"]
    assert without and len(without) < len(specs)
    assert "DBDDPG is a reconstruction" not in report.fig2_report(without, "smoke", tmp_path, {"command": "t"}).read_text()
