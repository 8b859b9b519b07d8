"""`python -m harness evaluate RUN_DIR`: replay a run's greedy policy (or one head of it) on seeded episodes.

What is replayed is checked first (`load_run`), so that "the run's own evaluation episodes" are this run's: config.yaml
says which run it is; meta.json is checked whatever its status says (a seal that no longer holds is refused as altered,
and a status word the harness does not write is named as unknown); a finished run must pass
`harness.rundir.verify_manifest` (sealed, every file as the run wrote it, agent.pt included) and still hold its agent.pt
(a committed record may leave it out for its size); agent.pt's CRCs must hold and the config it stores (algorithm, seed,
every key that changes results) must be config.yaml's; a run in progress or ended before finishing is read from its
checkpoint.pt as a resume reads it (`harness.agent_file.read_checkpoint`), never from an agent.pt it has not sealed. Each refusal
is one line naming the file and why. The episodes are `harness.episodes`'s: a fresh env per policy, reset k seeded
with `episode_seed(S, k, EVAL_STREAM)`, S the run's seed unless `--seed` says otherwise, so the greedy policy on the
default seed and `eval_episodes` episodes repeats the run's last evaluation exactly. Nothing is written unless
`--video`.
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

import algorithms
from algorithms.config import ConfigError

from .agent_file import config_differences, load_agent, read_checkpoint
from .cli import OneLineParser as _Parser
from .envs import make_env
from .episodes import EVAL_STREAM, Episode, episode_seed, run_episodes
from .outside_config import OUTSIDE_ALGOS
from .render import one_line
from .rundir import (
    AGENT,
    CHECKPOINT,
    CONFIG,
    EVALUATIONS,
    META,
    SB3_MODEL,
    comparable_config,
    read_config,
    read_evaluation_rows,
    read_meta,
    record_problem,
    verify_manifest,
)
from .status import FINISHED, MISSING, RUNNING, WRITTEN, effective_status
from .trials import torch_settings

HELP = """\
Evaluate a run's policy on seeded episodes: mean, std and a 95% confidence interval of the mean return
(Student t), and each episode's return. Reads RUN_DIR/agent.pt, or RUN_DIR/checkpoint.pt while the run is still
training, after checking that it is the run's own (its manifest, its CRCs, its config against config.yaml).
Episode k of a policy starts from reset(seed=episode_seed(S, k, stream=1)) on a fresh env, as the run's own
evaluations do; S is the run's seed unless --seed is given.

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


def t975(df: int) -> float:
    """The 97.5% quantile of Student's t with `df` degrees of freedom (scipy's)."""
    if df < 1:
        raise ValueError("df must be >= 1")
    from scipy.stats import t

    return float(t.ppf(0.975, df))


@dataclasses.dataclass(frozen=True)
class Stats:
    n: int
    mean: float
    std: float  # population std (np.std), as evaluations.csv reports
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
    cfg: dict  # config.yaml's
    run_dir: Path
    source: str  # rundir.AGENT or rundir.CHECKPOINT
    step: int  # training steps behind the weights
    status: str  # the run's status in harness.status's words (a dead `running` is interrupted; no meta.json: missing)

    @property
    def note(self) -> str:
        total = self.cfg.get("total_steps")
        if self.source == AGENT and self.status == MISSING:
            return (f"agent.pt at step {self.step} with no {META} beside it: not a checked record (no manifest to check it "
                    f"against; only that it is the agent of the run {CONFIG} names)")
        if self.source == AGENT:
            return f"finished run, agent.pt at step {self.step}"
        of = f" of {total}" if total else ""
        if self.status in (RUNNING, MISSING):
            return f"run in progress: evaluating its checkpoint at step {self.step}{of}"
        return f"run {self.status} before finishing: evaluating its checkpoint at step {self.step}{of}"


def load_run(run_dir: Path | str) -> LoadedRun:
    """The agent of a run directory, checked to be the run's own (see the module docstring): a finished run's agent.pt
    (its record checked whole), else the checkpoint.pt of a run in progress or ended before finishing. meta.json is checked
    whatever its status says (`_checked_status`), so editing the status word turns no check off."""
    run_dir = _run_folder(Path(run_dir))
    cfg = _run_config(run_dir)
    agent_path, ckpt_path = run_dir / AGENT, run_dir / CHECKPOINT
    for look in range(2):  # a run may finish (agent.pt written, meta.json sealed, checkpoint.pt removed) between the looks
        meta = read_meta(run_dir)
        status = _checked_status(run_dir, meta)
        if status == FINISHED or (meta is None and agent_path.exists()):
            return _finished_run(run_dir, cfg, meta)
        if ckpt_path.exists():
            try:
                return _checkpoint_run(run_dir, cfg, status)
            except ConfigError:
                if agent_path.exists() and look == 0:
                    continue
                raise
        if agent_path.exists() and look == 0:
            continue
        if agent_path.exists():
            raise ConfigError(f"{run_dir}: agent.pt beside a {META} that says {status!r}, and no checkpoint.pt: not a finished run's "
                              f"record (a run seals its agent when it finishes, and is evaluated from its checkpoint until then); "
                              "evaluate replays a run's own record only")
        break
    raise ConfigError(f"{run_dir}: neither agent.pt (a finished run) nor checkpoint.pt (a run in progress) here; "
                      f"is it a run directory? (python -m harness train ... run_dir={run_dir})")


def _checked_status(run_dir: Path, meta: dict | None) -> str:
    """meta.json's status, after the check that fits every status: a seal (or a manifest) that no longer holds is refused as
    altered whatever the status says (`rundir.record_problem`); a status word this harness does not write is named as
    unknown, since no check is known to fit it. A `running` run whose process is dead reads as interrupted."""
    problem = record_problem(meta, run_dir)
    if problem:
        raise ConfigError(f"{run_dir}: not as the run left it ({problem}); evaluate replays a run's own record only")
    status = effective_status(meta, run_dir)
    if meta is not None and status not in WRITTEN:
        said = f"status {meta['status']!r} is unknown" if "status" in meta else "has no status"
        raise ConfigError(f"{run_dir / META}: {said}; this harness writes {', '.join(WRITTEN)}, and evaluate checks a run by its "
                          "status, so it cannot tell which check fits this one")
    return status


def _run_folder(run_dir: Path) -> Path:
    if not run_dir.exists():
        raise ConfigError(f"{run_dir}: no such run directory")
    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: not a folder; give a run directory (the run_dir= of python -m harness train)")
    return run_dir


def _run_config(run_dir: Path) -> dict:
    """config.yaml, which says which run the folder holds; not one of an outside library's runs, which keep their model in
    that library's format."""
    cfg = read_config(run_dir)
    if cfg is None:
        raise ConfigError(f"{run_dir}: no {CONFIG}, so nothing says which run this is; evaluate replays a run directory "
                          f"(python -m harness train ... run_dir={run_dir})")
    name = (cfg.get("algo") or {}).get("name") if isinstance(cfg.get("algo"), dict) else None
    if name in OUTSIDE_ALGOS or (run_dir / SB3_MODEL).exists():
        raise ConfigError(f"{run_dir}: a run of algo={name or 'sb3_td3'}, an outside library's agent (the outside reference): evaluate "
                          f"replays this harness's agents (agent.pt) only; its model is {run_dir / SB3_MODEL}, for Stable-Baselines3's "
                          f"TD3.load, and its own evaluations are in {EVALUATIONS}")
    if name is None or not isinstance(cfg.get("env"), dict) or "seed" not in cfg:
        raise ConfigError(f"{run_dir / CONFIG}: not a run config (needs algo, env and seed)")
    return cfg


def _finished_run(run_dir: Path, cfg: dict, meta: dict | None) -> LoadedRun:
    """agent.pt of a run: a finished run's record as it wrote it, the agent there, its CRCs whole, its config config.yaml's."""
    path = run_dir / AGENT
    if meta is not None:  # a finished run's (`load_run` comes here for those, and for an agent.pt with no meta.json)
        problems = verify_manifest(run_dir, meta)
        if problems:
            raise ConfigError(f"{run_dir}: not as the run left it ({problems[0]}); evaluate replays a run's own record only")
    if not path.exists():
        raise ConfigError(f"{path}: missing: this finished run's record is kept without its agent (committed runs leave it out "
                          "for its size); train the same config into a new run_dir to replay it (a trial is a pure function "
                          "of its config and seed)")
    agent, stored = load_agent(path)
    differences = config_differences(comparable_config(stored), comparable_config(cfg), CONFIG)
    if differences:
        raise ConfigError(f"{path}: the agent of another run than the one {CONFIG} names ({differences}); evaluate replays a run's "
                          "own agent")
    step = int((meta or {}).get("steps") or cfg.get("total_steps") or 0)
    return LoadedRun(agent, cfg, run_dir, AGENT, step, FINISHED if meta is not None else MISSING)


def _checkpoint_run(run_dir: Path, cfg: dict, status: str) -> LoadedRun:
    """The networks of checkpoint.pt, read as a resume reads it, in a fresh agent of config.yaml."""
    path = run_dir / CHECKPOINT
    state = read_checkpoint(path, comparable_config(cfg))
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
        raise ConfigError(f"{path}: does not fit the agent of {CONFIG} ({one_line(e, 100)})") from None
    return LoadedRun(agent, cfg, run_dir, CHECKPOINT, step, status)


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


def _check_numbers(args) -> None:
    """Every number of the command line, before any file is read."""
    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes}: must be a whole number >= 1")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed {args.seed}: must be a whole number >= 0")
    if args.max_steps is not None and args.max_steps < 1:
        raise ConfigError(f"--max-steps {args.max_steps}: must be a whole number >= 1")
    if args.fps is not None and not (0 < args.fps <= 1000):
        raise ConfigError(f"--fps {args.fps:g}: must be a number in (0, 1000]")


@dataclasses.dataclass(frozen=True)
class VideoRequest:
    """--video and what shapes it, checked before the run is loaded (a bad suffix or a missing writer is one line first)."""

    path: Path
    kind: str  # "gif" or "mp4"
    size: tuple[int, int] | None  # None: by the number of tiles
    fps: float | None
    fast: bool

    def spec(self, env_id: str, tiles: int):
        from .render import RenderSpec

        width, height = self.size or _default_size(tiles)
        return RenderSpec(env_id, width, height, fast=self.fast)


def _video_request(args) -> VideoRequest | None:
    if args.video is None:
        if args.fps is not None or args.size is not None or args.fast_render:
            raise ConfigError("--fps, --size and --fast-render shape the video: give --video FILE.gif or FILE.mp4 too")
        return None
    from .render import check_output

    size = _parse_size(args.size) if args.size is not None else None
    folder = Path(args.video).parent
    if not folder.is_dir():  # never create folders for a video (a typo would make them anywhere, even at /)
        raise ConfigError(f"--video {args.video}: the folder {folder} does not exist; create it first, or name a file in an existing folder")
    return VideoRequest(Path(args.video), check_output(Path(args.video)), size, args.fps, args.fast_render)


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


def cli(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    _check_numbers(args)
    video = _video_request(args)
    run = load_run(args.run_dir)
    env_id, seed = run.cfg["env"]["id"], int(run.cfg["seed"]) if args.seed is None else args.seed
    chosen = policies(run.agent, args.head)
    torch_settings(int(run.cfg.get("threads", 1)))  # as the run's own evaluations acted
    spec = video.spec(env_id, len(chosen)) if video else None
    render_env = spec.open() if spec else None  # one frame rendered: a rendering failure stops here, before any episode
    try:
        _print_header(run, chosen, args, seed)
        t0 = time.perf_counter()
        results = [(label, run_episodes(policy, env_id, seed, args.episodes, args.max_steps)) for label, policy in chosen]
        eval_s = time.perf_counter() - t0
        _print_results(results, args.head == "all")
        _print_own_evaluation(run, results, args)
        print(f"evaluated {sum(e.steps for _, eps in results for e in eps)} steps in {eval_s:.1f} s")
        if spec is not None:
            first, render_env = render_env, None  # the video's first recording closes it
            _video(video, spec, first, chosen, results, seed, args.max_steps)
    finally:
        if render_env is not None:
            from .render import close_env

            close_env(render_env)
    return 0


def _print_header(run: LoadedRun, chosen: list, args, seed: int) -> None:
    cfg, agent, env_id = run.cfg, run.agent, run.cfg["env"]["id"]
    heads = n_heads(agent)
    print(f"{run.run_dir}: {agent.name + (f', {heads} heads' if heads > 1 else '')} on {env_id}, trained with seed {cfg['seed']}; {run.note}")
    cap = f", cut at {args.max_steps} steps" if args.max_steps else ""
    seed_note = "the run's own evaluation episodes" if seed == int(cfg["seed"]) else f"--seed {seed}"
    print(f"{args.episodes} episode(s) per policy, fresh {env_id}, reset k seeded episode_seed({seed}, k, stream={EVAL_STREAM}) "
          f"for k = 0..{args.episodes - 1} ({seed_note}){cap}")
    if "greedy" in [label for label, _ in chosen] and agent.greedy_rule is not None:
        print(f"greedy = {agent.greedy_rule}")


def _print_own_evaluation(run: LoadedRun, results: list[tuple[str, list[Episode]]], args) -> None:
    """When the command repeats the run's evaluation at the weights' step (greedy, its seed, its episodes, uncut), whether
    evaluations.csv recorded the same mean."""
    repeats = (args.head == "greedy" and args.seed in (None, int(run.cfg["seed"])) and not args.max_steps
               and args.episodes == int(run.cfg.get("eval_episodes", -1)))
    own = _own_evaluation(run) if repeats else None
    if own is None:
        return
    same = math.isclose(own, summarize([e.ret for e in results[0][1]]).mean, rel_tol=1e-9, abs_tol=1e-9)
    print(f"the run's own evaluation at step {run.step} ({EVALUATIONS}): mean {own:.2f}, "
          f"{'the same' if same else 'DIFFERENT: these weights are not the ones it evaluated'}")


def _own_evaluation(run: LoadedRun) -> float | None:
    """mean_return of evaluations.csv at the weights' step, when the run recorded one there."""
    try:
        rows = [r for r in read_evaluation_rows(run.run_dir) if int(r["step"]) == run.step]
        return float(rows[-1]["mean_return"]) if rows else None
    except (OSError, KeyError, ValueError, TypeError, csv.Error):
        return None


def _fmt_ci(s: Stats) -> str:
    return "n/a (1 episode)" if math.isnan(s.ci_low) else f"[{s.ci_low:.2f}, {s.ci_high:.2f}]"


def _print_results(results: list[tuple[str, list[Episode]]], table: bool) -> None:
    stats = [(label, summarize([e.ret for e in eps]), eps) for label, eps in results]
    (_print_table if table else _print_one)(stats)
    print(CI_NOTE)


def _print_one(stats: list[tuple[str, Stats, list[Episode]]]) -> None:
    label, s, eps = stats[0]
    ci = _fmt_ci(s) + (f" (Student t, {s.n - 1} df)" if s.n > 1 else "")
    print(f"{label}: mean {s.mean:.2f}  std {s.std:.2f}  95% CI {ci}")
    print("returns: " + " ".join(f"{e.ret:.2f}" for e in eps))
    print("steps:   " + " ".join(str(e.steps) for e in eps))


def _print_table(stats: list[tuple[str, Stats, list[Episode]]]) -> None:
    """Every head and greedy: a row each, what greedy adds over the best and the worst head, and every return."""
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


def _video(video: VideoRequest, spec, first_env, chosen, results, seed: int, max_steps: int | None) -> None:
    """The first episode of every policy, one tile each, as the video file; each tile is checked against its evaluated
    first episode (rendering must not change the simulation)."""
    from .render import compose, env_fps, gif_frame_ms, record, write_video

    t0 = time.perf_counter()
    rate = env_fps(first_env)
    every = max(1, round(rate / (video.fps or (20.0 if video.kind == "gif" else 30.0))))
    fps = rate / every
    recordings = []
    for i, (label, policy) in enumerate(chosen):  # one fresh env per tile, as each policy's evaluation had, opened in turn
        env = first_env if i == 0 else spec.open()
        first_env = None
        recordings.append(record(spec, env, policy, label, episode_seed(seed, 0, EVAL_STREAM), every, max_steps))
        del env  # closed by `record`: no reference keeps its render context alive while the next tile renders
    for rec, (_, eps) in zip(recordings, results):
        if rec.episode_return != eps[0].ret or rec.length != eps[0].steps:
            print(f"note: the rendered episode of {rec.label} ({rec.length} steps, return {rec.episode_return:.2f}) differs from "
                  f"its evaluated first episode ({eps[0].steps} steps, return {eps[0].ret:.2f}): rendering changed the simulation",
                  file=sys.stderr)
    frames = compose(recordings, spec.width, spec.height)
    for rec in recordings:
        rec.frames.clear()  # the composed frames hold them now
    write_video(video.path, video.kind, frames, fps)
    h, w = frames[0].shape[:2]
    played = 1000.0 / gif_frame_ms(fps) if video.kind == "gif" else fps
    tiles = f", {len(recordings)} tiles of {spec.width}x{spec.height}" if len(recordings) > 1 else ""
    print(f"video: {video.path}: episode 0, {len(frames)} frames of {w}x{h}{tiles}, 1 frame per {every} step(s) of {rate:g}/s, "
          f"{played:.3g} fps, {video.path.stat().st_size / 1e6:.2f} MB, {spec.describe()}; {time.perf_counter() - t0:.1f} s")
