"""`python -m harness evaluate`: the numbers are the run's own evaluation episodes, every head alone is what a hand
loop over `actor.act_one(obs)[i]` gives, videos render offscreen (PyBullet and MuJoCo), bad input is one line, and an
agent.pt or checkpoint.pt that is not the run's own (foreign, corrupted, missing) is refused before any episode."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from algorithms.config import ConfigError
from harness import config as harness_config
from harness import evaluate as ev
from harness import render
from harness.agent_file import save_agent
from harness.envs import make_env
from harness.episodes import episode_seed, evaluate
from harness.train import Trial, run_trial

from .conftest import ACT_DIM, OBS_DIM, algo_config, box, make_agent

SMOKE = ["algo=multi_td3", "algo.n_heads=3", "budget=smoke", "progress=false", "algo.hidden=[64,64]"]


def train(run_dir: Path, *extra: str, on_evaluation=None) -> Path:
    cfg = harness_config.load([*SMOKE, f"run_dir={run_dir}", *extra])
    return run_trial(cfg, on_evaluation=on_evaluation)


@pytest.fixture(scope="module")
def hopper(tmp_path_factory) -> Path:
    """A finished Multi-TD3 (N=3) smoke run on PyBullet's Hopper."""
    return train(tmp_path_factory.mktemp("eval") / "hopper", "env=hopper")


@pytest.fixture(scope="module")
def mujoco_hopper(tmp_path_factory) -> Path:
    """The same on MuJoCo's Hopper-v5."""
    return train(tmp_path_factory.mktemp("eval") / "mujoco_hopper", "env=mujoco_hopper")


@pytest.fixture(scope="module")
def in_progress(tmp_path_factory) -> Path:
    """A run stopped at its last evaluation: config.yaml and checkpoint.pt, no agent.pt; meta.json says running."""
    run_dir = tmp_path_factory.mktemp("eval") / "in_progress"
    with pytest.raises(Exception, match="stopped"):
        train(run_dir, "env=hopper", on_evaluation=lambda step, evals: step == 300)
    assert (run_dir / "checkpoint.pt").exists() and not (run_dir / "agent.pt").exists()
    return run_dir


@pytest.fixture
def mujoco_gl():
    """Leave MUJOCO_GL as it was (the command sets it when unset)."""
    saved = os.environ.get("MUJOCO_GL")
    yield
    if saved is None:
        os.environ.pop("MUJOCO_GL", None)
    else:
        os.environ["MUJOCO_GL"] = saved


def cli(argv, capsys) -> tuple[int, str, str]:
    """The real entry point, `python -m harness evaluate ...` in this process (`harness.__main__.main`, which turns a
    ConfigError into `error: <msg>` and exit 2): (exit code, stdout, stderr)."""
    from harness.__main__ import main

    capsys.readouterr()
    rc = main(["evaluate", *(str(a) for a in argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def returns_line(out: str, label: str | None = None) -> list[str]:
    if label is None:
        line = next(ln for ln in out.splitlines() if ln.startswith("returns: "))
        return line.split()[1:]
    line = next(ln for ln in out.splitlines() if ln.startswith(f"  {label} "))
    return line[len(label) + 2:].split()


def hand_episodes(agent, env_id: str, seed: int, episodes: int, head: int) -> list[float]:
    """Head `head` alone, written out: a fresh env, seeded resets, `actor.act_one(obs)[head]`."""
    env = make_env(env_id)
    out = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=episode_seed(seed, ep, stream=1))
        total, done = 0.0, False
        while not done:
            with torch.inference_mode():
                action = agent.actor.act_one(torch.as_tensor(obs, dtype=torch.float32))[head].numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        out.append(total)
    env.close()
    return out


def numbers(out: str) -> str:
    """The output less its timings."""
    return re.sub(r"in [0-9.]+ s", "in T s", out)


# --- numbers ----------------------------------------------------------------------------------------
def test_greedy_is_the_runs_own_evaluation(hopper, capsys):
    run = ev.load_run(hopper)
    cfg = run.cfg
    mean, std = evaluate(run.agent, cfg["env"]["id"], cfg["seed"], 3)
    episodes = ev.run_episodes(run.agent, cfg["env"]["id"], cfg["seed"], 3)
    s = ev.summarize([e.ret for e in episodes])
    assert (s.mean, s.std) == (mean, std)

    rc, out, err = cli([hopper, "--episodes", 3], capsys)
    assert rc == 0, err
    assert f"greedy: mean {mean:.2f}  std {std:.2f}" in out
    assert returns_line(out) == [f"{e.ret:.2f}" for e in episodes]
    assert "finished run, agent.pt at step 300" in out and "Student t, 2 df" in out
    assert not list(hopper.glob("*.gif")) and not list(hopper.glob("*.mp4"))

    rc, out, _ = cli([hopper, "--episodes", cfg["eval_episodes"]], capsys)  # the run's last evaluation, repeated
    assert rc == 0 and "(evaluations.csv): mean" in out and "the same" in out


def test_head_all_is_each_head_alone_and_greedy(hopper, capsys):
    run = ev.load_run(hopper)
    env_id, seed = run.cfg["env"]["id"], run.cfg["seed"]
    rc, out, err = cli([hopper, "--head", "all", "--episodes", 2], capsys)
    assert rc == 0, err
    for i in range(3):
        expected = hand_episodes(run.agent, env_id, seed, 2, i)
        assert [e.ret for e in ev.run_episodes(ev.HeadPolicy(run.agent, i), env_id, seed, 2)] == expected
        assert returns_line(out, f"head {i}") == [f"{r:.2f}" for r in expected]
        s = ev.summarize(expected)
        row = next(ln for ln in out.splitlines() if ln.startswith(f"head {i} "))
        assert row.split()[2:4] == [f"{s.mean:.2f}", f"{s.std:.2f}"]
    greedy = [e.ret for e in ev.run_episodes(run.agent, env_id, seed, 2)]
    assert returns_line(out, "greedy") == [f"{r:.2f}" for r in greedy]
    assert "greedy - best head (head " in out and "greedy - worst head (head " in out


def test_same_seed_same_numbers_other_seed_differs(hopper, capsys):
    a = cli([hopper, "--episodes", 2, "--seed", 3], capsys)
    b = cli([hopper, "--episodes", 2, "--seed", 3], capsys)
    c = cli([hopper, "--episodes", 2, "--seed", 4], capsys)
    assert a[0] == b[0] == c[0] == 0
    assert numbers(a[1]) == numbers(b[1])
    assert returns_line(a[1]) != returns_line(c[1])
    run = ev.load_run(hopper)
    assert returns_line(a[1]) == [f"{e.ret:.2f}" for e in ev.run_episodes(run.agent, run.cfg["env"]["id"], 3, 2)]


def test_run_in_progress_evaluates_its_checkpoint(in_progress, capsys):
    cfg = yaml.safe_load((in_progress / "config.yaml").read_text())
    with Trial(cfg, in_progress, progress=False) as trial:  # closes its env: a leaked one holds a PyBullet client
        trial.load_checkpoint()
    mean, std = evaluate(trial.agent, cfg["env"]["id"], cfg["seed"], 2)

    rc, out, err = cli([in_progress, "--episodes", 2], capsys)
    assert rc == 0, err
    assert f"run stopped before finishing: evaluating its checkpoint at step {trial.step} of 300" in out
    assert f"greedy: mean {mean:.2f}  std {std:.2f}" in out

    meta = in_progress / "meta.json"
    saved = meta.read_text()
    try:
        meta.write_text(saved.replace('"status": "stopped"', '"status": "running"'))
        rc, out, _ = cli([in_progress, "--episodes", 2], capsys)
    finally:
        meta.write_text(saved)
    assert rc == 0 and f"run in progress: evaluating its checkpoint at step {trial.step} of 300" in out

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True).stdout
    try:  # running, but its process is gone (killed without a word): interrupted, not in progress
        meta.write_text(json.dumps({**json.loads(saved), "status": "running", "pid": int(dead)}))
        rc, out, _ = cli([in_progress, "--episodes", 2], capsys)
    finally:
        meta.write_text(saved)
    assert rc == 0 and f"run interrupted before finishing: evaluating its checkpoint at step {trial.step} of 300" in out, out


def test_heads_of_every_algorithm():
    obs = np.linspace(-1, 1, 5).astype(np.float32)
    td3 = make_agent("td3")
    assert [label for label, _ in ev.policies(td3, "all")] == ["head 0", "greedy"]
    np.testing.assert_array_equal(ev.HeadPolicy(td3, 0).act(obs), td3.act(obs, explore=False))
    with pytest.raises(ConfigError, match=r"--head 1: out of range; allowed are 0, greedy or all \(td3 has one actor"):
        ev.policies(td3, "1")
    db = make_agent("dbddpg", n_heads=4)
    assert [label for label, _ in ev.policies(db, "all")] == ["head 0", "head 1", "head 2", "head 3", "greedy"]
    with torch.inference_mode():
        proposals = db.actor(torch.as_tensor(obs)[None])[:, 0]  # [K, A]
        k = int(db.select(torch.as_tensor(obs)[None])[0][0])
    for i in range(4):
        np.testing.assert_array_equal(ev.HeadPolicy(db, i).act(obs), proposals[i].numpy())
    np.testing.assert_array_equal(ev.HeadPolicy(db, k).act(obs), db.act(obs, explore=False))


def test_confidence_interval_is_students_t():
    published = {1: 12.7062047362, 3: 3.1824463053, 9: 2.2621571628, 40: 2.0210753903, 200: 1.9718962236}  # t(0.975, df)
    for df, quantile in published.items():
        assert abs(ev.t975(df) - quantile) < 1e-9, df
    with pytest.raises(ValueError):
        ev.t975(0)
    x = [1.0, 2.0, 4.0, 7.0]
    s = ev.summarize(x)
    half = published[3] * np.std(x, ddof=1) / 2
    assert math.isclose(s.ci_low, np.mean(x) - half) and math.isclose(s.ci_high, np.mean(x) + half)
    assert s.std == np.std(x)
    assert math.isnan(ev.summarize([3.0]).ci_low)


# --- videos -----------------------------------------------------------------------------------------
def read_gif(path: Path) -> list[np.ndarray]:
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]


def tiles(frame: np.ndarray, rows: int, cols: int, w: int, h: int) -> list[np.ndarray]:
    """The lower halves of a grid's tiles (below the labels): a blank tile has std 0 there."""
    g = render.GAP
    return [frame[r * (h + g) + h // 2:r * (h + g) + h, c * (w + g):c * (w + g) + w] for r in range(rows) for c in range(cols)]


def test_bullet_gif_of_one_head(hopper, tmp_path, capsys):
    run = ev.load_run(hopper)
    video = tmp_path / "head1.gif"
    rc, out, err = cli([hopper, "--head", 1, "--episodes", 1, "--max-steps", 4, "--fps", 30, "--video", video], capsys)
    assert rc == 0, err
    length = ev.run_episodes(ev.HeadPolicy(run.agent, 1), run.cfg["env"]["id"], run.cfg["seed"], 1, max_steps=4)[0].steps
    frames = read_gif(video)  # 60 steps/s at 30 fps: every 2nd step
    assert len(frames) == render.expected_frames(length, 2) and frames[0].shape == (240, 320, 3)
    assert all(f[120:].std() > 10 for f in frames)  # a scene, not a blank image
    assert "PyBullet TinyRenderer" in out and f"{len(frames)} frames of 320x240" in out


def test_bullet_gif_grid_of_every_head(hopper, tmp_path, capsys):
    run = ev.load_run(hopper)
    video = tmp_path / "heads.gif"
    rc, out, err = cli([hopper, "--head", "all", "--episodes", 1, "--max-steps", 5, "--fps", 60, "--video", video], capsys)
    assert rc == 0, err
    env_id, seed = run.cfg["env"]["id"], run.cfg["seed"]
    lengths = [ev.run_episodes(p, env_id, seed, 1, max_steps=5)[0].steps for _, p in ev.policies(run.agent, "all")]
    frames = read_gif(video)
    assert len(frames) == max(render.expected_frames(n, 1) for n in lengths)
    assert frames[0].shape == (2 * 240 + render.GAP, 2 * 320 + render.GAP, 3)  # 4 tiles: heads 0-2 and greedy
    assert all(t.std() > 10 for t in tiles(frames[-1], 2, 2, 320, 240))
    assert "4 tiles of 320x240" in out
    assert "differs from" not in err  # each tile's episode is its policy's evaluated first episode


def test_mujoco_gif_grid_renders_offscreen(mujoco_hopper, tmp_path, capsys, mujoco_gl):
    video = tmp_path / "mujoco.gif"
    rc, out, err = cli([mujoco_hopper, "--head", "all", "--episodes", 1, "--max-steps", 6, "--fps", 25, "--size", "160x120",
                        "--video", video], capsys)
    if rc == 2 and "MuJoCo offscreen rendering" in err:
        pytest.skip(f"MuJoCo cannot render offscreen on this machine: {err.strip()}")
    assert rc == 0, err
    run = ev.load_run(mujoco_hopper)
    env_id, seed = run.cfg["env"]["id"], run.cfg["seed"]
    lengths = [ev.run_episodes(p, env_id, seed, 1, max_steps=6)[0].steps for _, p in ev.policies(run.agent, "all")]
    frames = read_gif(video)  # 125 steps/s at 25 fps: every 5th step
    assert len(frames) == max(render.expected_frames(n, 5) for n in lengths)
    assert frames[0].shape == (2 * 120 + render.GAP, 2 * 160 + render.GAP, 3)
    for frame in (frames[0], frames[-1]):  # every tile drawn, the later ones too (one GL context per tile, in turn)
        assert all(t.std() > 10 for t in tiles(frame, 2, 2, 160, 120))
    assert "MUJOCO_GL=" in out and "differs from" not in err

    fast = tmp_path / "fast.gif"  # no shadows or reflections: same frames count, still a scene
    rc, out, err = cli([mujoco_hopper, "--head", 0, "--episodes", 1, "--max-steps", 2, "--fps", 125, "--fast-render", "--video", fast], capsys)
    assert rc == 0, err
    frames = read_gif(fast)
    assert len(frames) == 3 and frames[0].shape == (240, 320, 3) and all(f[120:].std() > 10 for f in frames)
    assert "no shadows or reflections" in out


def test_mp4(hopper, tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg", reason="MP4 needs the video extra: pip install -e '.[video]'")
    import imageio.v2 as imageio

    video = tmp_path / "greedy.mp4"
    rc, out, err = cli([hopper, "--episodes", 1, "--max-steps", 4, "--fps", 60, "--video", video], capsys)
    assert rc == 0, err
    run = ev.load_run(hopper)
    length = ev.run_episodes(run.agent, run.cfg["env"]["id"], run.cfg["seed"], 1, max_steps=4)[0].steps
    with imageio.get_reader(video) as reader:
        assert reader.count_frames() == render.expected_frames(length, 1)
        assert reader.get_meta_data()["size"] == (320, 240)


def test_bullet_video_renders_after_client_0_is_freed():
    """Issue 34: pybullet 3.2.7's getDebugVisualizerCamera asks physics client 0 whatever client it names, and
    pybullet_envs_gymnasium's render() asked it before every frame. A leaked env held client 0 while the video env
    opened (on client 1); when the collector freed client 0, the next frame failed ("Not connected to physics server").
    Hold client 0, open the video env, free client 0, render."""
    spec = render.RenderSpec("HopperBulletEnv-v0", 160, 120)
    holder = make_env("HopperBulletEnv-v0")
    try:
        assert holder.unwrapped.physicsClientId == 0, "client 0 was taken before this test began: an env left open"
        video = spec.open()
        assert video.unwrapped.physicsClientId > 0
    finally:
        holder.close()  # client 0 is free now
    try:
        frames = [spec.frame(video)]
        for _ in range(2):
            video.step(np.zeros(video.action_space.shape, np.float32))
            frames.append(spec.frame(video))
    finally:
        render.close_env(video)
    assert all(f.shape == (120, 160, 3) and f[60:].std() > 10 for f in frames)  # a scene, not a blank image


@pytest.mark.parametrize("env_id", ["HopperBulletEnv-v0", "ReacherBulletEnv-v0"])  # a walker's camera, a manipulator's
def test_bullet_frames_are_the_envs_own_byte_for_byte(env_id):
    """The fix drops the debug camera's move before each frame (render.without_debug_camera). With client 0 connected,
    where the env's own render() works, the video env's frames are those of the env as pybullet_envs_gymnasium makes
    it, pixel for pixel, along a few steps."""
    import gymnasium as gym
    import pybullet

    from harness.envs import quiet_stdout

    spec = render.RenderSpec(env_id, 160, 120)
    ours = spec.open()
    with quiet_stdout():
        theirs = gym.make(env_id, render_mode="rgb_array")
        theirs.unwrapped._render_width, theirs.unwrapped._render_height = 160, 120
        theirs.reset(seed=0)
        theirs.render()  # as spec.open() renders a first frame
    try:
        assert pybullet.isConnected(0)
        assert type(theirs.unwrapped.camera).__name__ == "Camera" and type(ours.unwrapped.camera).__name__ != "Camera"
        rng = np.random.default_rng(0)
        low, high = ours.action_space.low, ours.action_space.high
        for _ in range(6):
            a, b = spec.frame(ours), spec.frame(theirs)
            assert a.std() > 10 and np.array_equal(a, b)
            action = rng.uniform(low, high).astype(np.float32)
            ours.step(action)
            theirs.step(action)
    finally:
        render.close_env(ours)
        render.close_env(theirs)


# --- bad input ----------------------------------------------------------------------------------------
def _files(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


@pytest.fixture
def bad(tmp_path, hopper, mujoco_hopper, monkeypatch, capsys, mujoco_gl):
    """Run a bad command: exit 2, one `error:` line, nothing written, no episode played."""

    def played(*a, **k):
        raise AssertionError("an episode ran before the input was refused")

    monkeypatch.setattr(ev, "run_episodes", played)
    runs = {"hopper": hopper, "mujoco": mujoco_hopper}

    def check(argv, match: str) -> str:
        argv = [runs.get(a, a) if isinstance(a, str) else a for a in argv]
        before = _files(tmp_path), _files(hopper), _files(mujoco_hopper)
        rc, out, err = cli(argv, capsys)
        assert rc == 2, (out, err)
        assert err.startswith("error: ") and err.count("\n") == 1, err
        assert re.search(match, err), err
        assert (_files(tmp_path), _files(hopper), _files(mujoco_hopper)) == before
        return err

    return check


def _config_only(folder: Path, source: Path) -> Path:
    """A folder holding `source`'s config.yaml and nothing else (no meta.json, so no manifest to check against)."""
    folder.mkdir()
    shutil.copy(source / "config.yaml", folder / "config.yaml")
    return folder


def test_bad_run_dirs(bad, tmp_path, hopper):
    bad([tmp_path / "nowhere"], "no such run directory")
    (tmp_path / "empty").mkdir()
    bad([tmp_path / "empty"], r"empty: no config.yaml, so nothing says which run this is")
    bad([_config_only(tmp_path / "config_only", hopper)], "neither agent.pt .* nor checkpoint.pt")
    garbage = _config_only(tmp_path / "garbage", hopper)
    (garbage / "agent.pt").write_bytes(os.urandom(4096))
    bad([garbage], r"garbage/agent.pt: not a readable agent file")
    truncated = _config_only(tmp_path / "truncated", hopper)
    data = (hopper / "agent.pt").read_bytes()
    (truncated / "agent.pt").write_bytes(data[: len(data) // 2])
    bad([truncated], r"truncated/agent.pt: not a readable agent file")
    wrong = _config_only(tmp_path / "wrong", hopper)
    torch.save({"format": 1, "kind": "agent", "algorithm": "td3"}, wrong / "agent.pt")
    bad([wrong], r"wrong/agent.pt: not a usable agent file")
    code = _config_only(tmp_path / "code", hopper)
    torch.save({"format": 1, "kind": "agent", "payload": Path("x")}, code / "agent.pt")  # loading it would need code
    bad([code], r"code/agent.pt: not a readable agent file \(UnpicklingError: Unsupported global: GLOBAL pathlib\.\w*Path was not "
        r"an allowed global by default\)")


def test_an_sb3_run_is_named_as_one(bad, tmp_path, in_progress):
    """The outside reference's runs (algo=sb3_td3) hold SB3's own model file, finished or not: one line that says so and where
    the model is, not 'is it a run directory?'."""
    finished = tmp_path / "sb3_done"
    finished.mkdir()
    cfg = yaml.safe_load((in_progress / "config.yaml").read_text())
    (finished / "config.yaml").write_text(yaml.safe_dump({**cfg, "algo": {"name": "sb3_td3"}}))
    (finished / "sb3_model.zip").write_bytes(b"PK")
    bad([finished], r"sb3_done: a run of algo=sb3_td3, an outside library's agent .* its model is .*sb3_done/sb3_model.zip")
    running = tmp_path / "sb3_running"
    shutil.copytree(in_progress, running)
    (running / "config.yaml").write_text(yaml.safe_dump({**cfg, "algo": {"name": "sb3_td3"}}))
    bad([running], r"sb3_running: a run of algo=sb3_td3, an outside library's agent")


def test_bad_heads_and_numbers(bad):
    bad(["hopper", "--head", 3], r"--head 3: out of range; allowed are 0\.\.2, greedy or all")
    bad(["hopper", "--head", -1], r"allowed are 0\.\.2")
    bad(["hopper", "--head", "best"], r"--head best: expected 0\.\.2, greedy or all")
    bad(["hopper", "--episodes", 0], r"--episodes 0: must be")
    bad(["hopper", "--seed", -1], r"--seed -1: must be")
    bad(["hopper", "--max-steps", 0], r"--max-steps 0: must be")
    bad(["hopper", "--fps", 10], r"give --video")
    bad(["hopper", "--fast-render"], r"give --video")
    bad(["hopper", "--episodes", "many"], r"--episodes: invalid int value")


def test_bad_videos(bad, tmp_path, monkeypatch):
    bad(["hopper", "--video", tmp_path / "a.avi"], r"cannot write \.avi; use FILE\.gif .* or FILE\.mp4")
    bad(["hopper", "--video", tmp_path / "noext"], r"cannot write a name without a suffix")
    bad(["hopper", "--video", tmp_path / "a.gif", "--size", "321x240"], r"--size 321x240: width and height must be even")
    bad(["hopper", "--video", tmp_path / "a.gif", "--head", 7], r"--head 7: out of range")
    bad(["hopper", "--video", "/nonexistent_h4b/dir/x.gif"], r"^error: --video /nonexistent_h4b/dir/x.gif: the folder /nonexistent_h4b/dir "
        r"does not exist; create it first")
    assert not Path("/nonexistent_h4b").exists()  # no folder made, not even at /
    bad(["hopper", "--video", tmp_path / "new" / "x.gif"], r"the folder .*/new does not exist")
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if the video extra were not installed
    bad(["hopper", "--video", tmp_path / "a.mp4"], r"MP4 needs imageio and imageio-ffmpeg .*pip install -e '\.\[video\]'")


def test_rendering_unavailable(bad, tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    bad(["mujoco", "--video", tmp_path / "a.gif"], r"MUJOCO_GL='bogus'.*MUJOCO_GL=egl.*MUJOCO_GL=osmesa")
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(render.ctypes.util, "find_library", lambda name: None)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    bad(["mujoco", "--video", tmp_path / "a.gif"], r"no EGL or OSMesa library found.*libegl1.*libosmesa6")


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit) as e:
        ev.cli(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "python -m harness evaluate runs/demo --head all" in out and "MUJOCO_GL" in out and "Student t" in out


def test_checkpoint_of_another_config_is_refused(bad, in_progress, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(in_progress, copy)
    cfg = yaml.safe_load((copy / "config.yaml").read_text())
    cfg["seed"] = 99
    (copy / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    bad([copy], r"copy/checkpoint.pt: a checkpoint of another run \(seed=0 \(this run: 99\)\); delete it to restart")


# --- what is replayed is the run's own ------------------------------------------------------------------
def _copy(run: Path, to: Path, drop: str | None = None) -> Path:
    shutil.copytree(run, to)
    if drop:
        (to / drop).unlink()
    return to


def _foreign_agent(path: Path, like: Path) -> None:
    """An agent.pt of another run: DDPG, seed 5, where `like` is a Multi-TD3 run with seed 0."""
    cfg = {**yaml.safe_load((like / "config.yaml").read_text()), "seed": 5, "algo": algo_config("ddpg")}
    save_agent(path, make_agent("ddpg", seed=5), cfg, box(OBS_DIM, -10, 10), box(ACT_DIM, -2, 2))


def _flip_a_weight(path: Path) -> None:
    """Change one byte in the middle of the largest tensor of a torch zip: torch.load reads it back without a word."""
    with zipfile.ZipFile(path) as zf:
        entry = max((i for i in zf.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    data = bytearray(path.read_bytes())
    name_len, extra_len = struct.unpack("<HH", data[entry.header_offset + 26:entry.header_offset + 30])
    data[entry.header_offset + 30 + name_len + extra_len + entry.file_size // 2] ^= 0x01
    path.write_bytes(bytes(data))
    torch.load(path, weights_only=True)  # still loads: only the checks can tell


def test_a_foreign_agent_is_refused(bad, tmp_path, hopper):
    sealed = _copy(hopper, tmp_path / "sealed")  # a finished run: its manifest names the agent.pt it wrote
    _foreign_agent(sealed / "agent.pt", hopper)
    bad([sealed], r"sealed: not as the run left it \(agent.pt: sha256 differs from the manifest in meta.json")
    unsealed = _copy(hopper, tmp_path / "unsealed", drop="meta.json")  # no manifest: its config must still be config.yaml's
    _foreign_agent(unsealed / "agent.pt", hopper)
    bad([unsealed], r"unsealed/agent.pt: the agent of another run than the one config.yaml names \(algo.name='ddpg' "
        r"\(config.yaml: 'multi_td3'\), seed=5 \(config.yaml: 0\)")


def test_an_agent_without_its_meta_json_is_evaluated_but_not_called_a_finished_run(tmp_path, hopper, capsys):
    """No meta.json: no manifest to check the agent against, so the output says so instead of "finished run"."""
    unsealed = _copy(hopper, tmp_path / "unsealed", drop="meta.json")
    rc, out, err = cli([unsealed, "--episodes", 1], capsys)
    assert rc == 0, err
    assert "with no meta.json beside it: not a checked record" in out and "finished run" not in out


def test_a_corrupted_agent_is_refused(bad, tmp_path, hopper):
    sealed = _copy(hopper, tmp_path / "sealed")
    _flip_a_weight(sealed / "agent.pt")
    bad([sealed], r"sealed: not as the run left it \(agent.pt: sha256 differs")
    unsealed = _copy(hopper, tmp_path / "unsealed", drop="meta.json")
    _flip_a_weight(unsealed / "agent.pt")
    bad([unsealed], r"unsealed/agent.pt: corrupted \(entry archive/data/\d+ fails its CRC check")


def test_a_finished_run_without_its_agent_or_with_an_edited_record_is_refused(bad, tmp_path, hopper):
    detached = _copy(hopper, tmp_path / "detached", drop="agent.pt")  # as a committed run: the record without its agent
    bad([detached], r"detached/agent.pt: missing: this finished run's record is kept without its agent")
    edited = _copy(hopper, tmp_path / "edited")
    (edited / "evaluations.csv").write_text((edited / "evaluations.csv").read_text().replace(",", ",1", 1))
    bad([edited], r"edited: not as the run left it \(evaluations.csv: sha256 differs")


def test_a_corrupted_checkpoint_is_refused_as_a_resume_refuses_it(bad, tmp_path, in_progress, capsys):
    copy = _copy(in_progress, tmp_path / "copy")
    _flip_a_weight(copy / "checkpoint.pt")
    refused = bad([copy], r"copy/checkpoint.pt: corrupted \(entry archive/data/\d+ fails its CRC check.*rm .*copy/checkpoint.pt")
    from harness.__main__ import main

    assert main(["train", f"run_dir={copy}", *SMOKE, "env=hopper"]) == 2
    assert capsys.readouterr().err == refused  # the resume refuses the same file, with the same words


def test_a_refused_agent_prints_no_torch_warning(hopper, tmp_path):
    """A TorchScript archive as agent.pt: torch warns before it refuses to load one weights-only; the command prints its one
    line and nothing else (a fresh process: pytest would otherwise catch the warning itself)."""
    folder = _config_only(tmp_path / "script", hopper)
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), folder / "agent.pt")
    proc = subprocess.run([sys.executable, "-m", "harness", "evaluate", str(folder)], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith(f"error: {folder}/agent.pt: not a readable agent file (RuntimeError: Cannot use ``weights_only=True`` "
                                  "with TorchScript archives") and proc.stderr.count("\n") == 1, proc.stderr
