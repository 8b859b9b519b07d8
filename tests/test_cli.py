"""The command line: deterministic runs, run-directory contents, and bad input refused before any work."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import algorithms
from harness import config as harness_config
from harness.__main__ import main

CONF = Path(__file__).resolve().parent.parent / "harness" / "conf"
TINY = ["env=pendulum", "budget=smoke", "total_steps=300", "start_steps=100", "eval_every=100", "eval_episodes=1",
        "checkpoint_every=0", "progress=false", "algo.hidden=[32,32]", "algo.buffer_size=1000"]


def train(tmp_path: Path, name: str, *extra: str) -> Path:
    run_dir = tmp_path / name
    assert main(["train", *TINY, f"run_dir={run_dir}", *extra]) == 0
    return run_dir


@pytest.mark.parametrize("algo", list(algorithms.REGISTRY))
def test_same_seed_same_bytes_other_seed_differs(tmp_path, algo):
    a = train(tmp_path, "a", f"algo={algo}", "seed=1")
    b = train(tmp_path, "b", f"algo={algo}", "seed=1")
    c = train(tmp_path, "c", f"algo={algo}", "seed=2")
    ev = lambda d: (d / "evaluations.csv").read_bytes()  # noqa: E731
    assert ev(a) == ev(b)
    assert ev(a) != ev(c)
    rows = ev(a).decode().splitlines()
    assert rows[0] == "step,mean_return,std_return"
    assert [int(r.split(",")[0]) for r in rows[1:]] == [0, 100, 200, 300]
    assert len({r.split(",")[1] for r in rows[1:]}) > 1  # the policy changed while training


def test_run_directory_records_config_metrics_and_provenance(tmp_path):
    run = train(tmp_path, "run", "algo=multi_td3", "algo.n_heads=3", "seed=4")
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["algo"]["n_heads"] == 3 and cfg["seed"] == 4 and cfg["total_steps"] == 300
    assert cfg["algo"]["actor_lr"] == 1e-3  # the pendulum env config's per-env setting is applied and recorded
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["steps"] == 300
    assert {"commit", "versions", "machine", "wall_time_s"} <= set(meta)
    assert meta["versions"]["torch"].startswith("2.")
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"step", "critic_loss", "actor_loss", "q_mean", "penalty", "head"} <= set(header)
    assert not (run / "checkpoint.pt").exists()
    from harness.runner import _progress

    assert _progress(run) == 300  # what the runner's progress bar reads while a trial runs elsewhere
    assert _progress(tmp_path / "nowhere") == 0


def test_cli_config_print_and_env_ids(capsys):
    assert main(["train", "--cfg", "env=HalfCheetahBulletEnv-v0", "algo=multi_td3"]) == 0
    out = yaml.safe_load(capsys.readouterr().out)
    assert out["env"]["name"] == "halfcheetah" and out["algo"]["n_heads"] == 10 and out["algo"]["beta"] == 1e-6
    assert main(["train", "--cfg", "env=InvertedPendulumBulletEnv-v0"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["env"]["id"] == "InvertedPendulumBulletEnv-v0"


BAD = [
    (["algo=multi_td3", "algo.n_heads=0"], "algo.n_heads=0: allowed is a whole number >= 1"),
    (["algo=multi_td3", "algo.mask_prob=1.5"], "algo.mask_prob=1.5: allowed is a number in (0, 1]"),
    (["algo=multi_td3", "algo.mask_prob=0"], "algo.mask_prob=0: allowed is a number in (0, 1]"),
    (["algo=multi_td3", "algo.beta=-1e-6"], "algo.beta=-1e-06: allowed is a number >= 0"),
    (["algo=multi_td3", "algo.beta=abc"], "algo.beta='abc': expected a finite number"),
    (["algo=multi_td3", "algo.betta=1"], "algo.betta: unknown key; did you mean algo.beta?"),
    (["total_stpes=10"], "total_stpes: unknown key; did you mean total_steps?"),
    (["hydra.run.dir=/tmp/elsewhere"], "hydra.run.dir: unknown key"),  # Hydra takes it, and the harness would ignore it
    (["algo=td3", "algo.hidden.0=5"], "algo.hidden.0: unknown key"),  # Hydra takes a list item; a width is set whole
    (["total_steps=ten"], "total_steps='ten': expected a whole number"),
    (["algo=td4"], f"algo='td4': unknown algo; known are {', '.join(harness_config.group_options('algo'))}"),
    (["env=NoSuchEnv-v9"], "env='NoSuchEnv-v9': not a registered Gymnasium id"),
    (["budget=huge"], "budget='huge': unknown budget; known are " + ", ".join(p.stem for p in sorted((CONF / "budget").glob("*.yaml")))),
    (["device=gpu"], "device='gpu': allowed is cpu, cuda, cuda:<index> or auto"),
]


@pytest.mark.parametrize("overrides,message", BAD, ids=[b[1].split(":")[0] for b in BAD])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, overrides, message):
    run_dir = tmp_path / "run"
    assert main(["train", f"run_dir={run_dir}", *overrides]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err, err
    assert len(err.splitlines()) == 1
    assert not run_dir.exists()


@pytest.mark.parametrize("argv,prog", [(["train", "--nope"], "python -m harness train"),
                                       (["reproduce", "fig2", "--seeds"], "python -m harness reproduce"),
                                       (["evaluate"], "python -m harness evaluate"),
                                       (["bench", "--nope"], "python -m harness bench")])
def test_every_command_reports_a_usage_error_as_one_line(capsys, argv, prog):
    # each command's parser is harness.cli.OneLineParser (the CLI class lives in the harness, not in algorithms/)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {prog}: ") and err.endswith(f"; see {prog} --help"), err
    assert len(err.splitlines()) == 1


def test_one_line_parser_lives_in_the_harness():
    import algorithms.config
    from harness.cli import OneLineParser

    assert not hasattr(algorithms.config, "OneLineParser")
    with pytest.raises(algorithms.config.ConfigError, match=r"^x: argument --k: invalid int value: 'a'; see x --help$"):
        p = OneLineParser(prog="x")
        p.add_argument("--k", type=int)
        p.parse_args(["--k", "a"])


def test_bad_input_from_a_real_process_exits_2(tmp_path):
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "harness", "train", "algo=multi_td3", "algo.n_heads=-3", f"run_dir={run_dir}"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: algo.n_heads=-3: allowed is a whole number >= 1"
    assert not run_dir.exists()


def test_existing_run_with_other_config_is_refused_not_overwritten(tmp_path, capsys):
    run = train(tmp_path, "run", "algo=td3")
    before = (run / "evaluations.csv").read_bytes()
    assert main(["train", *TINY, f"run_dir={run}", "algo=td3", "seed=9"]) == 2
    assert "holds a run with a different config" in capsys.readouterr().err
    assert (run / "evaluations.csv").read_bytes() == before


def test_profile_command_prints_both_timings(capsys):
    assert main(["profile", "--iterations", "30", "--actions", "50", "algo=multi_td3", "algo.n_heads=3", "env=pendulum",
                 "algo.hidden=[16,16]"]) == 0
    out = capsys.readouterr().out
    assert "ms/iter" in out and "ms/action" in out and "multi_td3 on Pendulum-v1" in out
    assert main(["profile", "--iterations", "0"]) == 2


def test_git_commit_is_dirty_for_code_changes_not_for_regenerated_reports(tmp_path):
    """Provenance: rewriting results under reports/ leaves the commit clean; editing code marks it +dirty."""
    import importlib.util
    import shutil

    repo = tmp_path / "repo"
    (repo / "harness").mkdir(parents=True)
    (repo / "reports").mkdir()
    shutil.copy(Path(__file__).resolve().parent.parent / "harness" / "provenance.py", repo / "harness" / "provenance.py")
    (repo / "reports" / "table1.md").write_text("old\n")
    git = lambda *a: subprocess.run(["git", "-C", str(repo), *a], check=True, capture_output=True, text=True).stdout.strip()  # noqa: E731
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    spec = importlib.util.spec_from_file_location("provenance_copy", repo / "harness" / "provenance.py")
    prov = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(prov)
    head = git("rev-parse", "HEAD")
    assert prov.git_commit() == head
    (repo / "reports" / "table1.md").write_text("regenerated\n")
    assert prov.git_commit() == head
    (repo / "harness" / "provenance.py").write_text((repo / "harness" / "provenance.py").read_text() + "\n# edit\n")
    assert prov.git_commit() == head + "+dirty"
