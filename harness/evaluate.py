"""`python -m harness evaluate RUN_DIR`: replay a run's greedy policy (or one head of it) on seeded episodes.

A finished run is read from its `agent.pt`; a run still going (no agent.pt, a `checkpoint.pt`) is rebuilt from
its `config.yaml` and the checkpoint's networks. Episodes are those of the run's own evaluations: a fresh env
per policy, reset `k` seeded with `episode_seed(S, k, stream=1)`, S the run's seed unless `--seed` says
otherwise, so the greedy policy on the default seed and `eval_episodes` episodes repeats the run's last
evaluation exactly. Nothing is written unless `--video`.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

import algorithms
from algorithms.config import ConfigError

from .agent_file import CHECKPOINT_FORMAT, load_agent, load_weights_only
from .cli import OneLineParser as _Parser
from .envs import make_env
from .render import one_line
from .rundir import AGENT, CHECKPOINT, CONFIG, comparable_config, effective_status, read_config, read_meta
from .train import episode_seed

HELP = """\
Evaluate a run's policy on seeded episodes: mean, std and a 95% confidence interval of the mean return
(Student t), and each episode's return. Reads RUN_DIR/agent.pt, or RUN_DIR/checkpoint.pt while the run is still
training. Episode k of a policy starts from reset(seed=episode_seed(S, k, stream=1)) on a fresh env, as the run's
own evaluations do; S is the run's seed unless --seed is given.

heads (--head):
  greedy  the algorithm's evaluation action: Multi-TD3's Eq. 4, argmax_i Q1(s, pi_i(s)); DBDDPG's
          argmax_k sum_j c_j Q_j(s, pi_k(s)); TD3's and DDPG's one actor (default)
  i       actor head i alone (Multi-TD3's head i, DBDDPG's proposal k=i; TD3 and DDPG have head 0 only)
  all     every head alone and greedy, on the same episodes, as a table: what the selection adds over the
          best and the worst head

video (--video FILE.gif | FILE.mp4): the first episode, rendered offscreen (no display needed): PyBullet envs
  with PyBullet's CPU renderer (TinyRenderer), MuJoCo -v5 envs with MuJoCo's offscreen renderer through
  MUJOCO_GL=egl or osmesa (set to the first one found when unset). With --head all, one tile per head and
  greedy, side by side, on the same episode. GIF needs Pillow; MP4 needs pip install -e '.[video]'.

examples:
  python -m harness evaluate runs/demo
  python -m harness evaluate runs/demo --episodes 20 --seed 7
  python -m harness evaluate runs/demo --head all
  python -m harness evaluate runs/demo --head 2 --video head2.gif
  python -m harness evaluate runs/demo --head all --video heads.mp4 --max-steps 500
  MUJOCO_GL=osmesa python -m harness evaluate runs/mujoco_demo --video walk.gif --fast-render
"""

CI_NOTE = ("std: over episodes, population (np.std, as in evaluations.csv); "
           "95% CI of the mean: mean +- t(0.975, K-1) * s / sqrt(K), s the sample std (ddof=1), Student t")

# t(0.975, df) for df = 1..30; beyond, the Cornish-Fisher expansion (error < 3e-8 for df > 30)
_T975 = (12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004, 2.262157, 2.228139,
         2.200985, 2.178813, 2.160369, 2.144787, 2.13145, 2.119905, 2.109816, 2.100922, 2.093024, 2.085963,
         2.079614, 2.073873, 2.068658, 2.063899, 2.059539, 2.055529, 2.051831, 2.048407, 2.04523, 2.042272)


def t975(df: int) -> float:
    """The 97.5% quantile of Student's t with `df` degrees of freedom."""
    if df < 1:
        raise ValueError("df must be >= 1")
    if df <= len(_T975):
        return _T975[df - 1]
    z, n = 1.959963984540054, float(df)
    return (z + (z**3 + z) / (4 * n) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * n**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * n**3)
            + (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / (92160 * n**4))


@dataclasses.dataclass(frozen=True)
class Stats:
    n: int
    mean: float
    std: float  # population std (np.std), as harness.train.evaluate reports
    ci_low: float  # nan with one episode
    ci_high: float


def summarize(returns: list[float]) -> Stats:
    x = np.asarray(returns, np.float64)
    mean, std = float(np.mean(x)), float(np.std(x))
    if len(x) < 2:
        return Stats(len(x), mean, std, math.nan, math.nan)
    half = t975(len(x) - 1) * float(np.std(x, ddof=1)) / math.sqrt(len(x))
    return Stats(len(x), mean, std, mean - half, mean + half)


# --- the run --------------------------------------------------------------------------------------
@dataclasses.dataclass
class LoadedRun:
    agent: algorithms.Agent
    cfg: dict
    run_dir: Path
    source: str  # "agent.pt" or "checkpoint.pt"
    step: int  # training steps behind the weights
    status: str  # meta.json's status ("finished", "running", ...), "unknown" without one

    @property
    def note(self) -> str:
        total = self.cfg.get("total_steps")
        if self.source == "agent.pt":
            return f"finished run, agent.pt at step {self.step}"
        of = f" of {total}" if total else ""
        if self.status in ("running", "unknown"):
            return f"run in progress: evaluating its checkpoint at step {self.step}{of}"
        return f"run {self.status} before finishing: evaluating its checkpoint at step {self.step}{of}"


def load_run(run_dir: Path | str) -> LoadedRun:
    """The agent of a run directory: its agent.pt, else (a run still training) config.yaml + checkpoint.pt."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise ConfigError(f"{run_dir}: no such run directory")
    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: not a folder; give a run directory (the run_dir= of python -m harness train)")
    meta = _read_meta(run_dir)
    status = effective_status(meta) if meta is not None else "unknown"  # running with a dead pid: interrupted
    _refuse_outside_run(run_dir)
    agent_path, ckpt_path = run_dir / AGENT, run_dir / CHECKPOINT
    for _ in range(2):  # a run may finish (agent.pt written, then checkpoint.pt removed) between the looks
        if agent_path.exists():
            agent, cfg = _load_agent_file(agent_path)
            step = int((meta or {}).get("steps") or cfg.get("total_steps") or 0)
            return LoadedRun(agent, cfg, run_dir, "agent.pt", step, "finished")
        if ckpt_path.exists():
            try:
                return _load_checkpoint(run_dir, ckpt_path, status)
            except ConfigError:
                if agent_path.exists():
                    continue
                raise
        break
    raise ConfigError(f"{run_dir}: neither agent.pt (a finished run) nor checkpoint.pt (a run in progress) here; "
                      f"is it a run directory? (python -m harness train ... run_dir={run_dir})")


def _refuse_outside_run(run_dir: Path) -> None:
    """An outside library's run (algo=sb3_td3) keeps its model in that library's format, which this command does not replay."""
    from .outside import MODEL_FILE, OUTSIDE_ALGOS

    try:
        name = ((read_config(run_dir) or {}).get("algo") or {}).get("name")
    except (ConfigError, AttributeError):
        name = None
    if name in OUTSIDE_ALGOS or (run_dir / MODEL_FILE).exists():
        raise ConfigError(f"{run_dir}: a run of algo={name or 'sb3_td3'}, an outside library's agent (the outside reference): evaluate "
                          f"replays this harness's agents (agent.pt) only; its model is {run_dir / MODEL_FILE}, for Stable-Baselines3's "
                          "TD3.load, and its own evaluations are in evaluations.csv")


def _read_meta(run_dir: Path) -> dict | None:
    try:
        meta = read_meta(run_dir)
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def _load_agent_file(path: Path) -> tuple[algorithms.Agent, dict]:
    try:
        return load_agent(path)
    except ConfigError:
        raise
    except Exception as e:  # a readable file with the wrong contents: missing keys, tensors of the wrong shape
        raise ConfigError(f"{path}: not a usable agent file ({one_line(e, 100)}); agent.pt is written when a run finishes") from None


def _load_checkpoint(run_dir: Path, path: Path, status: str) -> LoadedRun:
    way_out = "a run in progress rewrites it at its next checkpoint; wait, or train the run to the end"
    cfg_path = run_dir / CONFIG
    try:
        cfg = yaml.safe_load(cfg_path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{run_dir}: checkpoint.pt but no config.yaml; not a run directory of this harness") from None
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{cfg_path}: not readable ({one_line(e, 100)})") from None
    if not isinstance(cfg, dict) or not isinstance(cfg.get("algo"), dict) or "env" not in cfg or "seed" not in cfg:
        raise ConfigError(f"{cfg_path}: not a run config (needs algo, env and seed)")
    state = load_weights_only(path, "checkpoint", way_out)
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: checkpoint format {state.get('format')!r}; this harness reads format {CHECKPOINT_FORMAT}")
    mine, theirs = comparable_config(cfg), state.get("identity") or {}
    if theirs != mine:
        diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
        raise ConfigError(f"{path}: a checkpoint of another config than {cfg_path.name} (differs in {', '.join(diff)})")
    env = make_env(cfg["env"]["id"])
    try:
        agent = algorithms.make(cfg["algo"]["name"], env.observation_space, env.action_space, cfg["algo"], int(cfg["seed"]),
                                "cpu", cfg.get("precision", "fp32"))
    finally:
        env.close()
    try:
        saved = state["agent"]
        for k, net in agent.networks().items():
            net.load_state_dict(saved["networks"][k])
        agent.load_extra_state(saved["extra"])
        step = int(state["step"])
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        raise ConfigError(f"{path}: does not fit the agent of {cfg_path.name} ({one_line(e, 100)})") from None
    return LoadedRun(agent, cfg, run_dir, "checkpoint.pt", step, status)


# --- policies -------------------------------------------------------------------------------------
class HeadPolicy:
    """Actor head `head` alone, acting as `Agent.act(obs, explore=False)` does: fp32, no noise, no autograd."""

    def __init__(self, agent: algorithms.Agent, head: int):
        self.agent, self.head = agent, head

    @torch.inference_mode()
    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.agent.device)
        return self.agent.actor.act_one(obs_t)[self.head].cpu().numpy().astype(np.float32, copy=False)


def n_heads(agent: algorithms.Agent) -> int:
    return int(agent.actor.n_heads)


GREEDY_RULE = {"multi_td3": "Eq. 4: argmax_i Q1(s, pi_i(s))", "dbddpg": "argmax_k sum_j c_j Q_j(s, pi_k(s))"}


def policies(agent: algorithms.Agent, head: str) -> list[tuple[str, object]]:
    """[(label, policy)] for `--head greedy | i | all`; a bad head is one line naming the allowed ones."""
    n = n_heads(agent)
    allowed = f"0, greedy or all ({agent.name} has one actor, head 0)" if n == 1 else f"0..{n - 1}, greedy or all ({agent.name} here has {n} heads)"
    if head == "greedy":
        return [("greedy", agent)]
    if head == "all":
        return [(f"head {i}", HeadPolicy(agent, i)) for i in range(n)] + [("greedy", agent)]
    try:
        index = int(head)
    except ValueError:
        raise ConfigError(f"--head {head}: expected {allowed}") from None
    if not 0 <= index < n:
        raise ConfigError(f"--head {head}: out of range; allowed are {allowed}")
    return [(f"head {index}", HeadPolicy(agent, index))]


# --- episodes -------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Episode:
    ret: float
    steps: int
    seed: int


def run_episodes(policy, env_id: str, seed: int, episodes: int, max_steps: int | None = None) -> list[Episode]:
    """`harness.train.evaluate`'s episodes (a fresh env, reset k with `episode_seed(seed, k, stream=1)`), each
    episode's return and length; `max_steps` cuts every episode there."""
    env = make_env(env_id)
    out = []
    try:
        for ep in range(episodes):
            s = episode_seed(seed, ep, stream=1)
            obs, _ = env.reset(seed=s)
            total, steps, done = 0.0, 0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy.act(obs, explore=False))
                total += float(reward)
                steps += 1
                done = terminated or truncated or (max_steps is not None and steps >= max_steps)
            out.append(Episode(total, steps, s))
    finally:
        env.close()
    return out


# --- the command ----------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m harness evaluate", description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (holds agent.pt, or checkpoint.pt while training)")
    p.add_argument("--episodes", type=int, default=10, metavar="K", help="episodes per policy (default: 10)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="episode seeds episode_seed(S, k, stream=1) (default: the run's seed)")
    p.add_argument("--head", default="greedy", metavar="greedy|i|all", help="which policy acts (default: greedy; see above)")
    p.add_argument("--max-steps", type=int, default=None, metavar="T", help="cut every episode after T steps (default: the env's time limit)")
    p.add_argument("--video", default=None, metavar="FILE", help="render the first episode to FILE.gif or FILE.mp4")
    p.add_argument("--fps", type=float, default=None, help="video frame rate: every round(env rate / fps)-th step is drawn, and played "
                   "in real time (default: 20 for GIF, 30 for MP4)")
    p.add_argument("--fast-render", action="store_true", help="MuJoCo envs: draw without shadows and reflections, about 7x "
                   "faster on a CPU (Mesa) renderer; no effect on PyBullet's")
    p.add_argument("--size", default=None, metavar="WxH", help="frame size, of each tile with --head all (default: 320x240; "
                   "240x180 for 5 to 12 tiles, 160x120 beyond)")
    return p


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size {text}: expected WIDTHxHEIGHT, e.g. 320x240") from None
    if w < 32 or h < 32 or w % 2 or h % 2 or w > 1920 or h > 1080:
        raise ConfigError(f"--size {text}: width and height must be even, from 32x32 to 1920x1080")
    return w, h


def _default_size(tiles: int) -> tuple[int, int]:
    return (320, 240) if tiles <= 4 else (240, 180) if tiles <= 12 else (160, 120)


def _fmt_ci(s: Stats) -> str:
    return "n/a (1 episode)" if math.isnan(s.ci_low) else f"[{s.ci_low:.2f}, {s.ci_high:.2f}]"


def _own_evaluation(run: LoadedRun) -> float | None:
    """mean_return of evaluations.csv at the weights' step, when the run recorded one there."""
    try:
        with open(run.run_dir / "evaluations.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if int(r["step"]) == run.step]
        return float(rows[-1]["mean_return"]) if rows else None
    except (OSError, KeyError, ValueError, TypeError):
        return None


def cli(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes}: must be a whole number >= 1")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed {args.seed}: must be a whole number >= 0")
    if args.max_steps is not None and args.max_steps < 1:
        raise ConfigError(f"--max-steps {args.max_steps}: must be a whole number >= 1")
    if args.fps is not None and not (0 < args.fps <= 1000):
        raise ConfigError(f"--fps {args.fps:g}: must be a number in (0, 1000]")
    if (args.fps is not None or args.size is not None or args.fast_render) and args.video is None:
        raise ConfigError("--fps, --size and --fast-render shape the video: give --video FILE.gif or FILE.mp4 too")
    size = _parse_size(args.size) if args.size is not None else None
    kind = None
    if args.video is not None:
        from .render import check_output

        folder = Path(args.video).parent
        if not folder.is_dir():  # never create folders for a video (a typo would make them anywhere, even at /)
            raise ConfigError(f"--video {args.video}: the folder {folder} does not exist; create it first, or name a file in an existing folder")
        kind = check_output(Path(args.video))  # before loading anything: a bad suffix or missing writer is caught first

    run = load_run(args.run_dir)
    cfg, agent = run.cfg, run.agent
    env_id, seed = cfg["env"]["id"], int(cfg["seed"]) if args.seed is None else args.seed
    chosen = policies(agent, args.head)
    torch.set_num_threads(int(cfg.get("threads", 1)))  # as the run's own evaluations acted
    torch.set_flush_denormal(True)

    spec = render_env = None
    if args.video is not None:
        from .render import RenderSpec

        width, height = size or _default_size(len(chosen))
        spec = RenderSpec(env_id, width, height, fast=args.fast_render)
        render_env = spec.open()  # one frame rendered: a rendering failure stops here, before any episode

    heads = n_heads(agent)
    algo = agent.name + (f", {heads} heads" if heads > 1 else "")
    print(f"{run.run_dir}: {algo} on {env_id}, trained with seed {cfg['seed']}; {run.note}")
    cap = f", cut at {args.max_steps} steps" if args.max_steps else ""
    seed_note = "the run's own evaluation episodes" if args.seed is None or args.seed == int(cfg["seed"]) else f"--seed {seed}"
    print(f"{args.episodes} episode(s) per policy, fresh {env_id}, reset k seeded episode_seed({seed}, k, stream=1) "
          f"for k = 0..{args.episodes - 1} ({seed_note}){cap}")
    if "greedy" in [label for label, _ in chosen] and agent.name in GREEDY_RULE:
        print(f"greedy = {GREEDY_RULE[agent.name]}")

    try:
        t0 = time.perf_counter()
        results = [(label, run_episodes(policy, env_id, seed, args.episodes, args.max_steps)) for label, policy in chosen]
        eval_s = time.perf_counter() - t0
        _print_results(results, args.head == "all")
        if (len(chosen) == 1 and args.head == "greedy" and args.seed in (None, int(cfg["seed"])) and not args.max_steps
                and args.episodes == int(cfg.get("eval_episodes", -1))):
            own = _own_evaluation(run)
            if own is not None:
                same = math.isclose(own, summarize([e.ret for e in results[0][1]]).mean, rel_tol=1e-9, abs_tol=1e-9)
                print(f"the run's own evaluation at step {run.step} (evaluations.csv): mean {own:.2f}, "
                      f"{'the same' if same else 'DIFFERENT: these weights are not the ones it evaluated'}")
        steps = sum(e.steps for _, eps in results for e in eps)
        print(f"evaluated {steps} steps in {eval_s:.1f} s")

        if spec is not None:
            first, render_env = render_env, None  # the video's first recording closes it
            _video(args, kind, spec, first, chosen, results, seed)
    finally:
        if render_env is not None:
            from .render import close_env

            close_env(render_env)
    return 0


def _print_results(results: list[tuple[str, list[Episode]]], table: bool) -> None:
    stats = [(label, summarize([e.ret for e in eps]), eps) for label, eps in results]
    if table:
        width = max(len(label) for label, _, _ in stats)
        print(f"{'policy':<{width}}  {'mean':>10}  {'std':>9}  {'95% CI of the mean (t)':>24}  {'mean steps':>10}")
        for label, s, eps in stats:
            print(f"{label:<{width}}  {s.mean:>10.2f}  {s.std:>9.2f}  {_fmt_ci(s):>24}  {np.mean([e.steps for e in eps]):>10.1f}")
        heads = [(label, s) for label, s, _ in stats if label != "greedy"]
        greedy = next(s for label, s, _ in stats if label == "greedy")
        best, worst = max(heads, key=lambda x: x[1].mean), min(heads, key=lambda x: x[1].mean)
        print(f"greedy - best head ({best[0]}): {greedy.mean - best[1].mean:+.2f}; greedy - worst head ({worst[0]}): {greedy.mean - worst[1].mean:+.2f}")
        print("returns:")
        for label, _, eps in stats:
            print(f"  {label:<{width}}  " + " ".join(f"{e.ret:.2f}" for e in eps))
    else:
        label, s, eps = stats[0]
        ci = _fmt_ci(s) + (f" (Student t, {s.n - 1} df)" if s.n > 1 else "")
        print(f"{label}: mean {s.mean:.2f}  std {s.std:.2f}  95% CI {ci}")
        print("returns: " + " ".join(f"{e.ret:.2f}" for e in eps))
        print("steps:   " + " ".join(str(e.steps) for e in eps))
    print(CI_NOTE)


def _video(args, kind, spec, first_env, chosen, results, seed) -> None:
    from .render import compose, env_fps, gif_frame_ms, record, write_video

    t0 = time.perf_counter()
    rate = env_fps(first_env)
    target = args.fps or (20.0 if kind == "gif" else 30.0)
    every = max(1, round(rate / target))
    fps = rate / every
    recordings = []
    for i, (label, policy) in enumerate(chosen):  # one fresh env per tile, as each policy's evaluation had
        env = first_env if i == 0 else spec.open()
        first_env = None
        recordings.append(record(spec, env, policy, label, episode_seed(seed, 0, stream=1), every, args.max_steps))
        del env
    for rec, (_, eps) in zip(recordings, results):
        if rec.episode_return != eps[0].ret or rec.length != eps[0].steps:
            print(f"note: the rendered episode of {rec.label} ({rec.length} steps, return {rec.episode_return:.2f}) differs from "
                  f"its evaluated first episode ({eps[0].steps} steps, return {eps[0].ret:.2f}): rendering changed the simulation",
                  file=sys.stderr)
    frames = compose(recordings, spec.width, spec.height)
    for rec in recordings:
        rec.frames.clear()  # the composed frames hold them now
    write_video(Path(args.video), kind, frames, fps)
    h, w = frames[0].shape[:2]
    played = 1000.0 / gif_frame_ms(fps) if kind == "gif" else fps
    size_mb = Path(args.video).stat().st_size / 1e6
    tiles = f", {len(recordings)} tiles of {spec.width}x{spec.height}" if len(recordings) > 1 else ""
    print(f"video: {args.video}: episode 0, {len(frames)} frames of {w}x{h}{tiles}, 1 frame per {every} step(s) of {rate:g}/s, "
          f"{played:.3g} fps, {size_mb:.2f} MB, {spec.describe()}; {time.perf_counter() - t0:.1f} s")
