"""Experiments are data: a yaml is found by its name and writes its own report, its claims name variants by key, an env
without a published reference is reported on raw returns (or refused, if the yaml says so), and the plan refuses what
would go wrong before any work, writing nothing."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

import algorithms
from harness import config as harness_config
from harness import experiment, plan
from harness.__main__ import main
from harness.rundir import backfill_manifest
from harness.runner import expand

NAMES = list(algorithms.REGISTRY)  # the algorithms a test's variants use: whatever the registry holds


def _snapshot(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): (p.stat().st_size if p.is_file() else -1) for p in sorted(root.rglob("*"))}


def refused(root: Path, capsys, argv: list[str]) -> str:
    """`python -m harness argv`: one `error:` line, exit 2, and nothing made or changed under `root`."""
    before = _snapshot(root)
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: ") and len(err.splitlines()) == 1, err
    assert _snapshot(root) == before
    return err


@pytest.fixture
def conf(tmp_path, monkeypatch) -> Path:
    """A folder of experiments of our own, outside the package (`HARNESS_EXTRA_CONF`)."""
    folder = tmp_path / "conf"
    (folder / "experiment").mkdir(parents=True)
    (folder / "reference").mkdir()
    monkeypatch.setenv(experiment.EXTRA, str(folder))
    return folder


def write_experiment(conf: Path, name: str, **fields) -> dict:
    """An experiment yaml of kind `returns` over two variants of registry algorithms, one claim between them."""
    a, b = NAMES[0], NAMES[1]
    spec = {"title": f"{name}: return over training", "report": "returns", "envs": ["hopper"], "normalisation": "rl_zoo_pybullet",
            "variants": {"B (long label)": [f"algo={b}", "algo.tau=0.01"], "B": [f"algo={b}"], "A": [f"algo={a}"]},
            "claims": [{"id": "1", "text": "B beats A", "test": "rank", "metric": "score", "a": "B", "b": "A"}], **fields}
    (conf / "experiment" / f"{name}.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return spec


def finish(specs, level: dict[str, float], spread: float = 1.0) -> None:
    """Each trial a finished run written by hand: step 0 untrained, then its variant's level (plus a little noise)."""
    rng = np.random.default_rng(0)
    for s in specs:
        s.run_dir.mkdir(parents=True)
        steps = list(range(0, int(s.config["total_steps"]) + 1, int(s.config["eval_every"])))
        value = level[s.variant] + spread * rng.normal()
        pd.DataFrame({"step": steps, "mean_return": [0.0] + [value] * (len(steps) - 1), "std_return": 0.0}).to_csv(
            s.run_dir / "evaluations.csv", index=False)
        (s.run_dir / "metrics.csv").write_text("step\n")
        (s.run_dir / "config.yaml").write_text(yaml.safe_dump(s.config, sort_keys=False))
        (s.run_dir / "meta.json").write_text(json.dumps({"status": "finished", "commit": "abc", "wall_time_s": 1.0}))
        backfill_manifest(s.run_dir)


def args(target: str, out: Path, *overrides: str, **kw) -> argparse.Namespace:
    base = dict(target=target, budget="smoke", jobs=None, out=str(out), backend="loky", scheduler=None, seeds=None, only=None,
                dry_run=False, report_only=False, overrides=list(overrides))
    return argparse.Namespace(**{**base, **kw})


# --- found by name -------------------------------------------------------------------------------------------------
def test_a_new_experiment_yaml_is_a_target_listed_with_its_title(conf, capsys):
    write_experiment(conf, "fig2_redq")
    assert "fig2_redq" in experiment.targets() and experiment.reports_of("fig2_redq") == ["fig2_redq"]
    with pytest.raises(SystemExit) as done:
        main(["reproduce", "--help"])
    assert done.value.code == 0
    listed = capsys.readouterr().out
    assert re.search(r"^  fig2_redq +fig2_redq: return over training$", listed, re.M), listed


def test_all_is_the_experiments_marked_in_all():
    marked = [n for n, e in experiment.catalogue().items() if e.in_all]
    assert experiment.reports_of("all") == marked and marked == ["fig2", "fig3", "table1"]
    assert experiment.experiments_of("all") == ["fig2", "fig3_n", "fig3_beta", "table1"]  # fig3's panels train for it


def test_a_new_experiment_writes_its_own_report_and_figures_beside_fig2(conf, tmp_path):
    write_experiment(conf, "fig2_redq", output="fig2_redq")
    out = tmp_path / "out"
    specs = expand(["fig2_redq"], "smoke", out, seeds=5)
    finish(specs, {"B (long label)": 1000.0, "B": 0.0, "A": 500.0})
    assert main(["reproduce", "fig2_redq", "--budget", "smoke", "--out", str(out), "--seeds", "5", "--report-only"]) == 0
    text = (out / "fig2_redq.md").read_text()
    assert text.startswith("# fig2_redq: return over training\n") and not (out / "fig2.md").exists()
    assert (out / "figures" / "fig2_redq.png").stat().st_size > 1000 and (out / "fig2_redq_scores.csv").exists()
    # claim (1) compares the variant keyed B (0) with A (500): contradicted; a label prefix would have found "B (long label)"
    (line,) = [x for x in text.splitlines() if x.startswith("- (1) B beats A")]
    assert line.startswith("- (1) B beats A: **contradicted**. On hopper: p = 0.00794") and "P(B > A) = 0.00" in line
    for variant in ("B (long label)", "B", "A"):  # every table has every variant
        assert f"| hopper | {variant} | 5 / 0 |" in text and f"| hopper | {variant} | 5 |" in text and f"\n| {variant} | " in text


def test_two_experiments_cannot_share_an_output(conf):
    write_experiment(conf, "fig2_redq", output="fig2")
    with pytest.raises(harness_config.ConfigError, match=r"output='fig2': already the output of fig2"):
        experiment.catalogue()


# --- claims and references -----------------------------------------------------------------------------------------
def test_a_claim_that_names_no_variant_is_refused_before_any_work(conf, tmp_path, capsys):
    write_experiment(conf, "bad_claim", claims=[{"id": "1", "text": "C beats A", "a": "C", "b": "A"}])
    err = refused(tmp_path, capsys, ["reproduce", "bad_claim", "--budget", "smoke", "--out", str(tmp_path / "out")])
    assert "bad_claim.yaml: claims[0].a='C': not a variant of the experiment; variants are B (long label), B, A" in err
    write_experiment(conf, "bad_test", claims=[{"id": "1", "text": "B beats A", "a": "B", "b": "A", "test": "t_test"}])
    err = refused(tmp_path, capsys, ["reproduce", "bad_test", "--budget", "smoke", "--out", str(tmp_path / "out")])
    assert "claims[0].test='t_test': unknown test for this report; allowed are rank, gain_difference" in err


def test_an_env_without_a_reference_is_reported_on_raw_returns_or_refused_when_the_yaml_says_so(conf, tmp_path, capsys):
    write_experiment(conf, "raw", envs=["pendulum"])  # rl_zoo_pybullet has no Pendulum return
    out = tmp_path / "out"
    finish(expand(["raw"], "smoke", out, seeds=5), {"B (long label)": -100.0, "B": -900.0, "A": -500.0})
    assert main(["reproduce", "raw", "--budget", "smoke", "--out", str(out), "--seeds", "5", "--report-only"]) == 0
    text = (out / "raw.md").read_text()
    assert "No normalisation reference (`harness/conf/reference/rl_zoo_pybullet.yaml`) for pendulum: every statistic below is on raw returns" in text
    assert "- (1) B beats A: **contradicted**. On pendulum: p = 0.00794" in text
    write_experiment(conf, "strict", envs=["pendulum"], unnormalised="refuse")
    err = refused(tmp_path, capsys, ["reproduce", "strict", "--budget", "smoke", "--out", str(tmp_path / "o2")])
    assert "experiment strict: env 'pendulum' has no high in harness/conf/reference/rl_zoo_pybullet.yaml" in err


def test_every_shipped_report_checks_at_every_budget(tmp_path):
    """Every experiment's kind, claims (tests, metrics, variant keys) and references hold at every budget."""
    from harness.report import KINDS

    for budget in harness_config.group_options("budget"):
        for target in experiment.targets():
            specs = plan.build_reports(target, budget, tmp_path)
            assert specs and all(s.kind in KINDS for s in specs), (budget, target)


# --- the plan ------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("blocker", ["fig2.md/", "figures"])
def test_an_output_path_in_the_way_is_refused_before_any_work_and_before_the_stamp(tmp_path, capsys, blocker):
    """A report path that is a folder, or `figures` that is a file: refused at once, and the folder is not stamped."""
    out = tmp_path / "out"
    out.mkdir()
    if blocker.endswith("/"):
        (out / blocker).mkdir()
    else:
        (out / blocker).write_text("not a folder\n")
    err = refused(tmp_path, capsys, ["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--report-only"])
    assert ("is a folder, where the report writes a file" if blocker.endswith("/") else "is a file, where the reports write a folder") in err
    assert not (out / "BUDGET").exists()


def test_overrides_are_checked_against_each_trials_own_algorithm(tmp_path, capsys):
    """fig3's trials all have a bootstrap mask: `algo.mask_prob` reaches each; fig2 has algorithms without one, and the
    refusal names the trial and variant whose algorithm lacks the key."""
    masked = {n for n, cls in algorithms.REGISTRY.items() if "mask_prob" in {f.name for f in dataclasses.fields(cls.Config)}}
    p = plan.build(args("fig3", tmp_path / "out", "algo.mask_prob=0.5"))
    assert p.to_run and {s.config["algo"]["name"] for s in p.to_run} <= masked
    assert all(s.config["algo"]["mask_prob"] == 0.5 for s in p.to_run)
    assert all(s.config["algo"]["name"] in masked for s in p.sources)  # fig2's others cannot take the key: no source, no error
    err = refused(tmp_path, capsys, ["reproduce", "fig2", "--budget", "smoke", "--out", str(tmp_path / "o2"), "algo.mask_prob=0.5"])
    assert re.search(r"fig2/hopper/\w+/seed0 \(variant '[^']+' of experiment fig2\): algo.mask_prob: unknown key", err), err


def test_the_report_written_last_knows_how_every_earlier_command_ended(tmp_path, monkeypatch):
    """Two commands in one folder: the report reads reproduce.json when it is written (under its lock), not as the
    command saw it when it started, so a command that ended meanwhile is not listed as running."""
    import harness.reproduce as reproduce

    out = tmp_path / "out"
    finish(expand(["fig2"], "smoke", out), {v: 10.0 for v in experiment.load("fig2", "smoke").variants})
    (out / "BUDGET").write_text("smoke\n")
    other = {"command": "python -m harness reproduce fig2 other", "target": "fig2", "status": "running", "pid": 1, "wall_time_s": 6.0,
             "jobs": 1, "started": "2026-01-01T10:00:00Z", "finished": None}
    (out / "reproduce.json").write_text(json.dumps({"history": [other]}))
    real = reproduce.rerender

    def other_ends_meanwhile(p):
        ran = real(p)
        (out / "reproduce.json").write_text(json.dumps({"history": [{**other, "status": "finished", "finished": "2026-01-01T10:00:06Z"}]}))
        return ran

    monkeypatch.setattr(reproduce, "rerender", other_ends_meanwhile)
    assert main(["reproduce", "fig2", "--budget", "smoke", "--out", str(out), "--report-only"]) == 0
    text = (out / "fig2.md").read_text()
    assert ("`python -m harness reproduce fig2 other`: 0.1 min, 1 parallel, trials trained: not recorded, finished 2026-01-01 10:00:06 UTC"
            in text)  # its entry records no count: said so, not left out


def test_an_unknown_report_kind_is_refused_naming_the_known_ones(conf, tmp_path, capsys):
    write_experiment(conf, "odd", report="histogram")
    err = refused(tmp_path, capsys, ["reproduce", "odd", "--budget", "smoke", "--out", str(tmp_path / "out")])
    assert "odd.yaml: report='histogram': unknown report kind; known are returns, panels" in err


def test_a_panel_alone_trains_its_own_trials_and_writes_the_report_it_is_shown_in(tmp_path):
    """`reproduce fig3_n` trains fig3_n's trials only, and writes fig3.md over both panels (the other's listed missing)."""
    p = plan.build(args("fig3_n", tmp_path / "out", report_only=True))
    assert [s.name for s in p.reports] == ["fig3"] and {s.experiment for s in p.to_run} == {"fig3_n"}
    assert {s.experiment for s in p.trials} == {"fig3_n", "fig3_beta"}
    assert main(["reproduce", "fig3_n", "--budget", "smoke", "--out", str(tmp_path / "out"), "--report-only"]) == 0
    text = (tmp_path / "out" / "fig3.md").read_text()
    assert "## Failed or missing trials" in text and "fig3_beta/hopper/" in text and "fig3_n/hopper/" in text
