"""The plan refuses what would silently go wrong: overrides of keys a command sets itself, counts out of range, nonsense
combinations, work that cannot fit in memory, broken files of an output folder. Each refusal is one `error:` line naming
the key and what sets it or what is allowed, exit 2, before any work, and nothing written."""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path

import gymnasium as gym
import pytest

import algorithms
from harness import config as harness_config
from harness.__main__ import main as harness_main
from sweeps.__main__ import main as sweeps_main

REPO = Path(__file__).resolve().parent.parent
SMOKE = ["--budget", "smoke"]
SMALL = ["algo.hidden=[16,16]", "algo.buffer_size=1000"]


def _snapshot(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): (p.stat().st_size if p.is_file() else -1) for p in sorted(root.rglob("*"))}


def refused(tmp_path: Path, capsys, command: str, argv: list[str]) -> str:
    """Run `command argv` in `tmp_path`; assert one `error:` line, exit 2, and no file or folder made or changed there."""
    before = _snapshot(tmp_path)
    capsys.readouterr()  # what the test printed before (optuna's log of a study it made) is not the command's
    code = sweeps_main(argv) if command == "sweeps" else harness_main([command, *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("error: ") and len(err.splitlines()) == 1, err
    assert _snapshot(tmp_path) == before
    return err


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative defaults (results/...) land here, where the snapshot sees them


# --- A. keys a command sets itself --------------------------------------------------------------------------------
OWNED = [
    ("sweeps", ["n", *SMOKE, "--out", "sw", "algo.n_heads=3"], "algo.n_heads=3: swept by `sweeps n`"),
    ("sweeps", ["beta", *SMOKE, "--out", "sw", "algo.beta=1e-3"], "algo.beta=1e-3: swept by `sweeps beta` (--beta-range LOW HIGH"),
    ("sweeps", ["beta", *SMOKE, "--out", "sw", "algo.n_heads=3"], "algo.n_heads=3: fixed by `sweeps beta`"),
    ("sweeps", ["n", *SMOKE, "--out", "sw", "seed=5"], "seed=5: set per run by the sweep (use --seeds N)"),
    ("sweeps", ["n", *SMOKE, "--out", "sw", "run_dir=x"], "run_dir=x: set per run by the sweep, under --studies (use --studies DIR)"),
    ("sweeps", ["n", *SMOKE, "--out", "sw", "env=pendulum"], "env=pendulum: set by the sweep (use --env NAME)"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "--seeds", "2", "seed=5"], "seed=5: set per trial by reproduce (use --seeds N)"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "run_dir=x"], "run_dir=x: set per trial by reproduce, under --out (use --out DIR)"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "budget=ci"], "budget=ci: set by reproduce (use --budget NAME)"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "budget.total_steps=5"], "budget.total_steps=5: part of the budget, which reproduce sets"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "+seed=5"], "+seed=5: set per trial by reproduce (use --seeds N)"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "++seed=5"], "++seed=5: set per trial by reproduce (use --seeds N)"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "~seed"], "~seed: set per trial by reproduce (use --seeds N)"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "env=pendulum"], "env=pendulum: set per trial by reproduce from the budget's env list"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "threads=2"], "threads=2: set per trial by reproduce (one torch thread per trial"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "progress=true"], "progress=true: set per trial by reproduce"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "algo.n_heads=3"],
     "algo.n_heads=3: set per variant by experiment fig2 (its variant 'DBDDPG (K=5)' sets algo.n_heads=5"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "algo=ddpg"], "algo=ddpg: set per variant by experiment fig2 (its variant 'DDPG' sets algo=ddpg"),
    ("reproduce", ["fig3", *SMOKE, "--out", "o", "algo.beta=0"], "algo.beta=0: set per variant by experiment fig3_beta (its variant 'beta=0'"),
    ("reproduce", ["table1", *SMOKE, "--out", "o", "+algo.n_heads=3"], "+algo.n_heads=3: set per variant by experiment table1"),
    ("reproduce", ["precision", *SMOKE, "--out", "o", "precision=bf16"], "precision=bf16: set per variant by experiment precision"),
    ("reproduce", ["explore", *SMOKE, "--out", "o", "algo.beta=1e-3"], "algo.beta=1e-3: set per variant by experiment explore"),
]


@pytest.mark.parametrize("command,argv,message", OWNED, ids=[f"{c} {' '.join(a)}" for c, a, _ in OWNED])
def test_an_override_of_a_key_the_command_sets_is_refused(tmp_path, capsys, command, argv, message):
    err = refused(tmp_path, capsys, command, argv)
    assert message in err and err.endswith("; remove the override"), err


def test_the_value_a_command_sets_anyway_and_run_keys_stay_allowed():
    from harness.plan import owned_keys
    from sweeps.__main__ import owned_keys as sweep_owned
    from sweeps.spaces import get_space

    owned = owned_keys("explore", "smoke")
    harness_config.refuse_owned(["progress=false", "threads=1", "total_steps=500", "algo.hidden=[16,16]", "eval_episodes=1"], owned)
    assert {"algo", "algo.n_heads", "algo.beta"} <= set(owned) and "total_steps" not in owned  # explore's run_keys are the budget's
    assert "algo.beta" not in owned_keys("fig2", "smoke") and "algo.beta" in owned_keys("fig3", "smoke")
    harness_config.refuse_owned(["algo.beta=0", "algo.hidden=[16,16]"], sweep_owned(get_space("n")))
    with pytest.raises(harness_config.ConfigError, match=r"^~algo.n_heads=3: swept by `sweeps n`"):
        harness_config.refuse_owned(["~algo.n_heads=3"], sweep_owned(get_space("n")))


# --- B. counts in range, checked before anything --------------------------------------------------------------------
BOUNDS = [
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "--seeds", "1001"], "--seeds=1001: allowed is a whole number from 1 to 1000"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "--jobs", "100000"], "--jobs=100000: allowed is a whole number from 1 to 1024"),
    ("reproduce", ["fig2", *SMOKE, "--out", "o", "--jobs", "-1"], "--jobs=-1: allowed is a whole number from 1 to 1024"),
    ("sweeps", ["beta", *SMOKE, "--out", "sw", "--trials", "100000"], "--trials=100000: allowed is a whole number from 1 to 10000"),
    ("sweeps", ["beta", *SMOKE, "--out", "sw", "--seeds", "5000"], "--seeds=5000: allowed is a whole number from 1 to 1000"),
    ("sweeps", ["beta", *SMOKE, "--out", "sw", "--workers", "5000"], "--workers=5000: allowed is a whole number from 1 to 1024"),
    ("sweeps", ["beta", *SMOKE, "--out", "sw", "--heartbeat", "0"], "--heartbeat=0: allowed is a whole number from 1 to 3600"),
    ("bench", ["--repeats", "1000", "--out", "b"], "--repeats=1000: allowed is a whole number from 1 to 100"),
    ("bench", ["--iterations", "0", "--out", "b"], "--iterations=0: allowed is a whole number from 1 to 1000000"),
    ("profile", ["--iterations", "100000000", "budget=smoke"], "--iterations=100000000: allowed is a whole number from 1 to 10000000"),
]


@pytest.mark.parametrize("command,argv,message", BOUNDS, ids=[f"{c} {' '.join(a)}" for c, a, _ in BOUNDS])
def test_counts_out_of_range_are_refused(tmp_path, capsys, command, argv, message):
    assert message in refused(tmp_path, capsys, command, argv)


def test_a_huge_seed_count_in_a_dry_run_is_refused_at_once(tmp_path, capsys):
    t0 = time.perf_counter()
    err = refused(tmp_path, capsys, "reproduce", ["fig2", *SMOKE, "--seeds", "100000", "--dry-run"])
    assert "--seeds=100000: allowed is a whole number from 1 to 1000" in err
    assert time.perf_counter() - t0 < 5  # before any trial is composed (it sat silent for 45 s)


# --- C. nonsense combinations ---------------------------------------------------------------------------------------
def test_warm_up_not_shorter_than_the_run_and_env_keys_that_go_nowhere_are_refused(tmp_path, capsys):
    err = refused(tmp_path, capsys, "train", ["budget=smoke", "start_steps=300", "run_dir=r"])
    assert "start_steps=300: not below total_steps=300" in err and "allowed is start_steps < total_steps" in err
    err = refused(tmp_path, capsys, "train", ["budget=smoke", "+env.kwargs={g: abc}", "run_dir=r"])
    assert "env.kwargs: not passed to the environment" in err and "allowed env keys are id, name, success" in err


def _compose(overrides: list[str]):
    from hydra import compose, initialize_config_module

    with initialize_config_module("harness.conf", version_base="1.3"):
        return compose("config", overrides=overrides)


def test_no_budget_and_env_default_starts_updates_after_the_run_ends():
    """Every budget with the default env, and with each env file that sets run keys itself (pendulum's warm-up), has
    its warm-up shorter than the run; pendulum keeps its 1,000-step warm-up wherever the budget's is not shorter."""
    from omegaconf import OmegaConf

    conf = harness_config.CONF_DIR
    own_keys = [p.stem for p in sorted((conf / "env").glob("*.yaml")) if {"start_steps", "total_steps"} & set(OmegaConf.load(p))]
    assert "pendulum" in own_keys
    for budget in harness_config.group_options("budget"):
        for env in [None, *own_keys]:
            cfg = _compose([f"budget={budget}", *([f"env={env}"] if env else [])])
            assert cfg.start_steps < cfg.total_steps, (budget, env)
            if env == "pendulum":
                assert cfg.start_steps == min(1000, OmegaConf.load(conf / "budget" / f"{budget}.yaml").start_steps)


# --- D. resources, before any folder --------------------------------------------------------------------------------
MEMORY = [
    (["algo=multi_td3", "algo.n_heads=100000"], "algo.n_heads=100000: a trial would need", "lower algo.n_heads"),
    (["algo.buffer_size=1e12"], "algo.buffer_size=1000000000000: a trial would need", "allowed here is algo.buffer_size <= "),
    (["algo.hidden=[100000,100000]"], "algo.hidden=[100000, 100000]: a trial would need", "lower algo.hidden"),
    (["algo.batch_size=10000000"], "algo.batch_size=10000000: larger than algo.buffer_size=1000000", "allowed is algo.batch_size <= algo.buffer_size"),
]


@pytest.mark.parametrize("overrides,message,allowed", MEMORY, ids=[m[1].split(":")[0] for m in MEMORY])
def test_a_trial_that_cannot_fit_in_memory_is_refused_naming_the_key(tmp_path, capsys, monkeypatch, overrides, message, allowed):
    monkeypatch.setattr(harness_config, "available_memory", lambda: 8e9)  # the same answer on any machine
    err = refused(tmp_path, capsys, "train", ["budget=smoke", "run_dir=run", *overrides])
    assert message in err and allowed in err, err
    if "would need" in message:
        assert "more than the 8 GB of free memory here" in err and "replay buffer" in err
    assert not (tmp_path / "run").exists()


def test_the_shipped_configs_fit_and_the_buffer_estimate_is_what_the_buffer_allocates(monkeypatch):
    from algorithms.buffer import ReplayBuffer

    monkeypatch.setattr(harness_config, "available_memory", lambda: 8e9)
    for algo in algorithms.REGISTRY:
        harness_config.load([f"algo={algo}", "env=halfcheetah"])  # 1M transitions and the paper's networks fit in 8 GB
    algo = harness_config.to_container(harness_config.load(["algo=multi_td3", "algo.n_heads=3", "algo.buffer_size=1000", "env=pendulum"]))["algo"]
    buffer = ReplayBuffer(1000, 3, 1, 3, "cpu")
    allocated = sum(a.nbytes for a in buffer._arrays.values())
    assert harness_config.memory_need(algo, 3, 1)["replay buffer"] == allocated


def test_the_memory_estimate_is_the_algorithms_own(monkeypatch):
    """harness.config asks the registered class for its bytes (`memory_bytes`), whatever its name; it knows no algorithm."""
    seen = []

    class Toy:
        @classmethod
        def memory_bytes(cls, config, obs_dim, act_dim):
            seen.append((config.batch_size, obs_dim, act_dim))
            return {"replay buffer": 1.0, "networks": 2.0}

    monkeypatch.setitem(algorithms.REGISTRY, "toy", Toy)
    assert harness_config.memory_need({"name": "toy", "batch_size": 7, "hidden": [4], "buffer_size": 10}, 3, 2) == {"replay buffer": 1.0, "networks": 2.0}
    assert seen == [(7, 3, 2)]


def test_parallel_trials_and_sweep_workers_are_checked_together(tmp_path, capsys, monkeypatch):
    from harness.envs import check_env_spaces

    hopper = check_env_spaces("HopperBulletEnv-v0")
    algo = harness_config.to_container(harness_config.load(["algo=multi_td3", "env=hopper", "budget=smoke"]))["algo"]
    one = sum(harness_config.memory_need(algo, *hopper).values())  # the largest fig2 trial at smoke
    monkeypatch.setattr(harness_config, "available_memory", lambda: 2.5 * one)
    err = refused(tmp_path, capsys, "reproduce", ["fig2", *SMOKE, "--out", "o", "--jobs", "4"])
    assert "--jobs=4: 4 trials at once need" in err and "allowed here is --jobs <= 2" in err
    err = refused(tmp_path, capsys, "sweeps", ["n", *SMOKE, "--out", "sw", "--workers", "3", "--env", "hopper"])
    assert "--workers=3: 3 trials at once need" in err and "allowed here is --workers <= 2" in err


def _needs_box2d(**kwargs):
    raise gym.error.DependencyNotInstalled('Box2D is not installed, you can install it by run `pip install swig` followed by '
                                           '`pip install "gymnasium[box2d]"`')


gym.register("PlanNeedsBox2D-v0", entry_point=_needs_box2d)
try:
    import Box2D  # noqa: F401

    BOX2D = True
except ImportError:
    BOX2D = False
DEPENDENCY_ENVS = ["PlanNeedsBox2D-v0", pytest.param("BipedalWalker-v3", marks=pytest.mark.skipif(BOX2D, reason="Box2D is installed"))]


@pytest.mark.parametrize("env_id", DEPENDENCY_ENVS)
@pytest.mark.parametrize("command", ["train", "sweeps", "profile"])
def test_a_missing_env_dependency_names_what_to_install(tmp_path, capsys, command, env_id):
    argv = {"train": ["budget=smoke", f"env={env_id}", "run_dir=run"], "profile": [f"env={env_id}"],
            "sweeps": ["beta", *SMOKE, "--out", "sw", "--env", env_id]}[command]
    err = refused(tmp_path, capsys, command, argv)
    assert f"env={env_id!r}: Box2D is not installed; install it: pip install \"gymnasium[box2d]\"" in err, err


# --- E. reproduce.json ----------------------------------------------------------------------------------------------
def _stamped(tmp_path: Path, name: str, budget: str = "smoke") -> Path:
    out = tmp_path / name
    out.mkdir()
    (out / "BUDGET").write_text(budget + "\n")
    return out


@pytest.mark.parametrize("text,what", [('{"history": [{"command": "python -m harness reproduce fig2"', "not valid JSON"),
                                       ("[1, 2]", "not a reproduce.json"), ('{"history": [3]}', "not a reproduce.json"),
                                       (b"\xff\xfe\x00garbage", "unreadable"),
                                       ('{"history": [{"command": "c", "wall_time_s": -5}]}', "history[0].wall_time_s=-5: a wall time"),
                                       ('{"history": [{"command": "c", "wall_time_s": NaN}]}', "history[0].wall_time_s=nan: a wall time")])
def test_a_broken_reproduce_json_is_one_line_with_the_way_out_before_any_training(tmp_path, capsys, text, what):
    out = _stamped(tmp_path, "o")
    path = out / "reproduce.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    for extra in ([], ["--report-only"], ["--dry-run"]):
        err = refused(tmp_path, capsys, "reproduce", ["fig2", *SMOKE, "--out", str(out), *SMALL, *extra])
        assert err.startswith(f"error: {path}: {what}") and f"move it aside (mv {path} {path}.broken)" in err, err
    assert not (out / "runs").exists()


def test_a_training_command_is_recorded_when_it_starts_and_when_it_ends(tmp_path):
    from harness.history import Sitting, read_run_info

    out = _stamped(tmp_path, "o")
    (out / "reproduce.json").write_text(json.dumps({"budget": "smoke", "history": [{"command": "old", "target": "fig2", "wall_time_s": 60.0}]}))
    sitting = Sitting(out, "fig2", "python -m harness reproduce fig2", 2)
    first = read_run_info(out / "reproduce.json")["history"]
    assert first[0] == {"command": "old", "target": "fig2", "wall_time_s": 60.0}
    assert {k: first[1][k] for k in ("status", "pid", "target", "finished")} == {"status": "running", "pid": os.getpid(), "target": "fig2",
                                                                                  "finished": None}
    history = sitting.end("finished", ["fig2/a/seed0", "fig2/b/seed0", "fig2/c/seed0"], 0, {"budget": "smoke", "wall_time_s": 1.0})
    assert len(history) == 2 and history[1]["status"] == "finished" and history[1]["trials_trained"] == 3 and history[1]["finished"]
    assert history[1]["trials"] == ["fig2/a/seed0", "fig2/b/seed0", "fig2/c/seed0"]  # what it trained, by id
    assert read_run_info(out / "reproduce.json")["history"] == history


@pytest.mark.parametrize("stop,code", [("KeyboardInterrupt", 130), ("Terminated", 143)])
def test_an_interrupted_sitting_is_recorded_as_interrupted_with_its_wall_time(tmp_path, capsys, monkeypatch, stop, code):
    import harness.runner as runner_module
    from harness.train import Terminated

    def interrupted(*args, **kwargs):
        time.sleep(0.2)
        raise {"KeyboardInterrupt": KeyboardInterrupt, "Terminated": Terminated}[stop]()

    monkeypatch.setattr(runner_module, "run_trials", interrupted)
    out = tmp_path / "o"
    assert harness_main(["reproduce", "fig2", *SMOKE, "--out", str(out), "--jobs", "1", *SMALL]) == code
    assert "interrupted:" in capsys.readouterr().err
    (entry,) = json.loads((out / "reproduce.json").read_text())["history"]
    assert entry["status"] == "interrupted" and entry["trials_trained"] == 0 and entry["wall_time_s"] >= 0.2 and entry["finished"]


def test_the_committed_reproduce_json_reads_as_before():
    from harness.history import command_history, read_run_info

    path = REPO / "reports" / "evidence" / "reproduce.json"
    raw = json.loads(path.read_text())
    assert read_run_info(path) == raw and command_history(read_run_info(path)) == raw["history"]


# --- F. messages that name the real problem -------------------------------------------------------------------------
def test_an_emptied_or_binary_budget_stamp_is_not_unstamped(tmp_path, capsys):
    for name, content in (("emptied", b""), ("binary", os.urandom(16) + b"\xff"), ("garbled", b"smoke ci\n")):
        out = tmp_path / name
        out.mkdir()
        (out / "BUDGET").write_bytes(content)
        (out / "fig2.md").write_text("the smoke report\n")
        err = refused(tmp_path, capsys, "reproduce", ["fig2", "--budget", "ci", "--report-only", "--out", str(out)])
        assert f"--out={str(out)!r}: its budget stamp {out / 'BUDGET'} is " in err and "fix it" in err and "or remove it" in err, err
        assert (out / "fig2.md").read_text() == "the smoke report\n"


def test_paths_that_cannot_become_folders_are_named_as_such(tmp_path, capsys):
    (tmp_path / "a_file").write_text("keep\n")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    long = "a" * 300
    cases = [
        ("reproduce", ["fig2", *SMOKE, "--out", "a_file"], "--out='a_file': is a file, not a folder"),
        ("reproduce", ["fig2", *SMOKE, "--out", "a_file/sub"], "--out='a_file/sub': a_file is a file, not a folder"),
        ("sweeps", ["beta", *SMOKE, "--out", "a_file/sub"], "--out='a_file/sub': a_file is a file, not a folder"),
        ("reproduce", ["fig2", *SMOKE, "--out", "dangling"], f"--out='dangling': dangling is a dangling symlink (to {str(tmp_path / 'nowhere')!r})"),
        ("train", ["budget=smoke", "run_dir=dangling/run"], "run_dir='dangling/run': dangling is a dangling symlink"),
        ("train", ["budget=smoke", f"run_dir={long}/run"], "a folder name of 300 bytes is longer than this file system allows (255)"),
        ("reproduce", ["fig2", *SMOKE, "--out", long], "a folder name of 300 bytes is longer than this file system allows (255)"),
        ("train", ["budget=smoke", "run_dir=runs/é"], """run_dir=runs/é: Hydra cannot read this value unquoted"""),
        ("reproduce", ["fig2", *SMOKE, "--out", "é"], "--out='é': the trials' run_dir would hold a character Hydra's override grammar cannot read"),
    ]
    for command, argv, message in cases:
        err = refused(tmp_path, capsys, command, argv)
        assert message in err, err
    assert "quote it: 'run_dir=\"runs/é\"'" in refused(tmp_path, capsys, "train", ["budget=smoke", "run_dir=runs/é"])


def test_a_quoted_unicode_run_dir_is_accepted():
    assert harness_config.load(["budget=smoke", 'run_dir="runs/é"']).run_dir == "runs/é"


def test_bench_refuses_a_cuda_device_that_is_not_here_before_any_timing(tmp_path, capsys):
    import torch

    err = refused(tmp_path, capsys, "bench", ["--device", "cuda:99", "--out", "b"])
    expected = "this machine has" if torch.cuda.is_available() else "no CUDA device is available here; use device=cpu"
    assert err.startswith("error: device='cuda:99': ") and expected in err, err


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_dask_scheduler_is_refused_quickly(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    port = _closed_port()
    t0 = time.perf_counter()
    err = refused(tmp_path, capsys, "reproduce", ["fig2", *SMOKE, "--out", "o", "--backend", "dask", "--scheduler", f"tcp://127.0.0.1:{port}"])
    assert f"--scheduler='tcp://127.0.0.1:{port}': nothing answers at 127.0.0.1:{port} within 3 s" in err, err
    assert time.perf_counter() - t0 < 20  # composing fig2 included; Dask itself waited 30 s
    err = refused(tmp_path, capsys, "reproduce", ["fig2", *SMOKE, "--out", "o", "--scheduler", f"tcp://127.0.0.1:{port}"])
    assert "only with --backend dask" in err


def test_a_report_only_sweep_without_a_study_creates_none(tmp_path, capsys):
    err = refused(tmp_path, capsys, "sweeps", ["beta", *SMOKE, "--out", "sw", "--report-only"])
    assert "--storage='sqlite:///sw/studies/beta-hopper-smoke.db': no study database at" in err and "run the sweep first" in err


def test_a_report_only_sweep_with_another_study_in_the_storage_names_those(tmp_path, capsys):
    import optuna

    (tmp_path / "st").mkdir()
    optuna.create_study(study_name="other", storage=f"sqlite:///{tmp_path / 'st' / 'db.db'}")
    err = refused(tmp_path, capsys, "sweeps", ["beta", *SMOKE, "--out", "sw", "--storage", f"sqlite:///{tmp_path / 'st' / 'db.db'}", "--report-only"])
    assert "--study-name='beta-hopper-smoke': no such study at" in err and "studies there: other" in err


def test_a_garbage_sqlite_storage_is_refused_before_any_budget_stamp(tmp_path, capsys):
    (tmp_path / "garbage.db").write_bytes(os.urandom(64))
    err = refused(tmp_path, capsys, "sweeps", ["beta", *SMOKE, "--out", "sw", "--storage", "sqlite:///garbage.db"])
    assert "--storage='sqlite:///garbage.db': 'garbage.db' is not an SQLite database" in err
    assert not (tmp_path / "sw").exists()


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
