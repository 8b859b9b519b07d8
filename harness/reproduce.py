"""`python -m harness reproduce`: expand, (dry-)run, profile, report. Validation happens before any work."""

from __future__ import annotations

import contextlib
import fcntl
import fnmatch
import json
import os
import re
import shlex
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from . import config as harness_config
from . import report
from .config import ConfigError
from .io import atomic_write_json
from .outside_config import OUTSIDE_ALGOS
from .runner import TARGETS, dedupe, expand, load_experiment, refuse_stale, run_trials, slug, status_of
from .train import resolve_device


def _table1_specs(budget: str, out: Path, extra: list[str]) -> dict[str, dict]:
    from . import config as harness_config

    exp = load_experiment("table1", budget)
    specs = {}
    for variant, overrides in exp.variants.items():
        cfg = harness_config.load([*overrides, f"env={exp.env}", f"budget={budget}", "seed=0", "progress=false", "threads=1",
                                   f"run_dir={out / 'runs' / 'table1' / slug(variant)}", *extra])
        specs[variant] = harness_config.to_container(cfg)
    return specs


def _profile_job(cfg: dict, iterations: int, actions: int) -> dict:
    from . import provenance
    from .profile import profile_config

    result = profile_config(cfg, iterations, actions)
    result.update(config=cfg, commit=provenance.git_commit(), versions=provenance.versions(), machine=provenance.machine(cfg["device"]))
    return result


def run_table1(budget: str, out: Path, extra: list[str], report_only: bool, refuse_stale: bool = True) -> dict[str, dict]:
    """Profile each variant in its own process, one after another (timings are not shared with other work).
    `report_only`: profile nothing; `refuse_stale=False`: read profiles of another config too (a re-rendered report)."""
    from .isolate import in_fresh_process
    from .rundir import PROFILE, comparable_config

    exp = load_experiment("table1", budget)
    specs = _table1_specs(budget, out, extra)
    rounds = int(exp.get("rounds") or 1)
    iterations, actions = -(-int(exp.iterations) // rounds), -(-int(exp.actions) // rounds)  # the protocol's total, split
    per_round: dict[str, list[dict]] = {v: [] for v in specs}
    for r in range(rounds):  # rounds outside, variants inside: a slow spell of the machine hits every variant alike
        for variant, cfg in specs.items():
            path = Path(cfg["run_dir"]) / (PROFILE if r == 0 else f"profile.round{r + 1}.json")
            stale = path.exists() and comparable_config(json.loads(path.read_text()).get("config") or {}) != comparable_config(cfg)  # as trials compare
            if stale and refuse_stale:
                raise ConfigError(f"run_dir={cfg['run_dir']!r}: holds a profile with a different config; choose another --out or delete it")
            if not path.exists() and not report_only:
                print(f"table1: profiling {variant}, round {r + 1} of {rounds} ({iterations} iterations, {actions} actions)", flush=True)
                res = in_fresh_process(_profile_job, cfg, iterations, actions)
                atomic_write_json(path, res)
            if path.exists():
                per_round[variant].append(json.loads(path.read_text()))
    return {v: merge_rounds(rs) for v, rs in per_round.items() if rs}


def merge_rounds(rounds: list[dict]) -> dict:
    """One profile from several rounds of one variant: per quantity, the mean of the round means and the std over every
    timed sample (within-round spread plus the spread of the round means); `rounds` keeps each round's own figures."""
    if len(rounds) == 1:
        return {**rounds[0], "rounds": rounds}
    merged = dict(rounds[0])
    for key in ("training_ms", "inference_ms"):
        means = np.array([r[key]["mean"] for r in rounds])
        stds = np.array([r[key]["std"] for r in rounds])
        merged[key] = {**rounds[0][key], "mean": float(means.mean()), "std": float(np.sqrt((stds ** 2).mean() + means.var())),
                       "median": float(np.median([r[key]["median"] for r in rounds]))}
    merged["rounds"] = rounds
    return merged


def estimate_seconds(specs, probe_iterations: int = 40) -> dict[tuple[str, str], float]:
    """Measured ms per training iteration for each distinct (variant, env), from a short probe."""
    from .profile import profile_config

    costs: dict[tuple[str, str], float] = {}
    for s in specs:
        key = (s.variant, s.env)
        if key not in costs:
            cfg = {**s.config, "algo": {**s.config["algo"], "buffer_size": 5000}}
            if cfg["algo"]["name"] in OUTSIDE_ALGOS:
                costs[key] = outside_seconds_per_step(cfg, probe_iterations)
            else:
                costs[key] = profile_config(cfg, probe_iterations, 1, warmup=300)["training_ms"]["median"] / 1e3
    return costs


def outside_seconds_per_step(cfg: dict, iterations: int, warmup: int = 300) -> float:
    """An outside library's training step (env step + update), timed over `iterations` steps after `warmup`."""
    import torch

    from .envs import make_env
    from .outside import build_model

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    model = build_model(cfg["algo"], make_env(cfg["env"]["id"]), int(cfg["seed"]), learning_starts=warmup // 2)
    model.learn(warmup)
    t0 = time.perf_counter()
    model.learn(iterations, reset_num_timesteps=False)
    return (time.perf_counter() - t0) / iterations


def command_history(previous: dict) -> list[dict]:
    """The training commands recorded in a `reproduce.json` so far (oldest first). A file written before the history
    existed holds one command, flat: it becomes the first entry."""
    if "history" in previous:
        return list(previous["history"])
    if "wall_time_s" in previous and "command" in previous:
        words = previous["command"].split()
        target = words[words.index("reproduce") + 1] if "reproduce" in words[:-1] else "?"
        return [{"target": target, "command": previous["command"], "wall_time_s": round(float(previous["wall_time_s"]), 1),
                 "jobs": previous.get("jobs"), "finished": None, "trials_trained": None}]
    return []


MAX_SEEDS, MAX_JOBS = 1000, 1024  # far beyond any budget (the paper: 4 seeds); a typo like --seeds 100000 is refused at once
HEARTBEAT_S = 30.0  # how often a running command's entry in reproduce.json updates its wall time (a SIGKILL loses at most this)


def check_counts(args) -> None:
    """--jobs and --seeds: whole numbers in a sane range, before anything is composed."""
    for option, value, high in (("--jobs", args.jobs, MAX_JOBS), ("--seeds", args.seeds, MAX_SEEDS)):
        if value is not None and not 1 <= value <= high:
            raise ConfigError(f"{option}={value}: allowed is a whole number from 1 to {high}")


def experiments_of(target: str) -> list[str]:
    """The experiments a target expands into (table1's variants are profiled, not trained, but they are variants too)."""
    return [*TARGETS[target], *(["table1"] if target in ("table1", "all") else [])]


def owned_keys(target: str, budget: str) -> dict[str, tuple[str, str | None]]:
    """Keys `reproduce` sets itself for every trial, and the keys each variant of the target's experiments sets: an
    override of one would silently replace them (every trial seed 5, every variant N = 3) while the report still names
    the variants. Keys an experiment lists as `run_keys` (explore's steps, taken from the budget) stay overridable."""
    owned: dict[str, tuple[str, str | None]] = {
        "seed": ("set per trial by reproduce (use --seeds N)", None),
        "run_dir": ("set per trial by reproduce, under --out (use --out DIR)", None),
        "budget": ("set by reproduce (use --budget NAME)", None),
        "budget.": ("part of the budget, which reproduce sets (use --budget NAME)", None),
        "env": ("set per trial by reproduce from the budget's env list (use --budget, or --only to pick trials)", None),
        "env.": ("set per trial by reproduce from the budget's env list (use --budget, or --only to pick trials)", None),
        "progress": ("set per trial by reproduce (one progress bar covers every trial)", "false"),
        "threads": ("set per trial by reproduce (one torch thread per trial; --jobs sets how many trials run at once)", "1"),
    }
    for name in experiments_of(target):
        exp = load_experiment(name, budget)
        run_keys = {harness_config.override_key(str(k)) for k in exp.get("run_keys") or []}
        for label, overrides in exp.variants.items():
            for o in overrides:
                key = harness_config.override_key(str(o))
                if key not in run_keys and key not in owned:
                    owned[key] = (f"set per variant by experiment {name} (its variant {label!r} sets {o}; "
                                  f"harness/conf/experiment/{name}.yaml)", None)
    return owned


def trial_count(target: str, budget: str, seeds: int | None) -> int:
    """How many trials `expand` will compose (without composing them)."""
    n = 0
    for name in TARGETS[target]:
        exp = load_experiment(name, budget)
        per_env = exp.get("variants_on") or {}
        k = seeds or int(exp.get("seeds") or OmegaConf.load(harness_config.CONF_DIR / "budget" / f"{budget}.yaml").reproduce.trials)
        n += sum(len(per_env[e]) if e in per_env else len(exp.variants) for e in exp.envs) * k
    return n


def check_scheduler(backend: str, scheduler: str | None, timeout_s: float = 3.0) -> None:
    """A Dask scheduler address must answer now (a TCP connect with a short timeout), not after Dask's 30 s."""
    if scheduler is None:
        return
    if backend != "dask":
        raise ConfigError(f"--scheduler={scheduler!r}: only with --backend dask (the loky backend runs on this machine)")
    m = re.fullmatch(r"(?:(\w+)://)?\[?([^\[\]/]+?)\]?(?::(\d+))?/?", scheduler)
    if not m or (m.group(1) or "tcp") not in ("tcp", "tls"):
        raise ConfigError(f"--scheduler={scheduler!r}: expected a scheduler address like tcp://HOST:8786")
    host, port = m.group(2), int(m.group(3) or 8786)
    hint = "start the scheduler there (dask scheduler) or leave --scheduler out for a local cluster"
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as e:
        raise ConfigError(f"--scheduler={scheduler!r}: nothing answers at {host}:{port} within {timeout_s:g} s ({e.strerror or e}); {hint}") from None
    try:  # something listens there: it must speak Dask (a proxy or another server accepts the connection, then sends garbage)
        from dask.distributed import Client
    except ImportError:
        raise ConfigError("--backend=dask: needs dask[distributed]; pip install -e '.[dask]'") from None
    try:
        Client(scheduler, timeout=f"{timeout_s:g}s").close()
    except Exception as e:  # noqa: BLE001 (TimeoutError, OSError, a MemoryError from a garbage handshake: all mean the same here)
        raise ConfigError(f"--scheduler={scheduler!r}: {host}:{port} does not answer as a Dask scheduler within {timeout_s:g} s "
                          f"({type(e).__name__}); {hint}") from None


def check_out_path(out: Path) -> None:
    """Each trial's run_dir (under --out) goes to Hydra as an override: a path its grammar cannot read unquoted would
    fail there, as a message about run_dir."""
    if harness_config.unreadable_override(f"run_dir={out}"):
        raise ConfigError(f"--out={str(out)!r}: the trials' run_dir would hold a character Hydra's override grammar cannot read (e.g. "
                          "a non-ASCII letter); choose a path of ASCII letters, digits and - _ . /")


def check_parallel_memory(specs, jobs: int, backend: str) -> None:
    """`jobs` trials train at once on this machine (loky): together they must fit in its free memory. (Each trial alone
    was checked when its config was validated.)"""
    if backend != "loky" or not specs:
        return
    from .envs import check_env_spaces

    def need(s) -> float:
        return sum(harness_config.memory_need(s.config["algo"], *check_env_spaces(s.config["env"]["id"])).values())

    largest = max(specs, key=need)
    harness_config.check_memory(largest.config["algo"], *check_env_spaces(largest.config["env"]["id"]), largest.config["device"],
                                copies=min(jobs, len(specs)), option="--jobs")


# --- reproduce.json: every training command, recorded when it starts and when it ends ---------------------------------
def read_run_info(path: Path) -> dict:
    """`<out>/reproduce.json`, checked before any work: a broken one is one line naming the file and the way out."""
    way_out = f"move it aside (mv {path} {path}.broken) and rerun: a new history starts there, the runs are kept"
    try:
        text = path.read_text()
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: unreadable ({getattr(e, 'strerror', None) or type(e).__name__}); {way_out}") from None
    try:
        info = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno}: cut or edited?); {way_out}") from None
    history = info.get("history", []) if isinstance(info, dict) else None
    if not isinstance(history, list) or not all(isinstance(h, dict) and isinstance(h.get("command"), str) for h in history):
        raise ConfigError(f"{path}: not a reproduce.json (expected an object whose history is a list of commands); {way_out}")
    if "history" not in info and "command" in info and not isinstance(info.get("wall_time_s"), (int, float)):
        raise ConfigError(f"{path}: not a reproduce.json (its command has no wall_time_s number); {way_out}")
    return info


@contextlib.contextmanager
def _locked(out: Path):
    """One writer of reproduce.json at a time: two commands in the same --out each keep their own entry."""
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class Sitting:
    """This command's entry in `<out>/reproduce.json`: written when training starts (`running`, with its pid), its wall
    time kept current every HEARTBEAT_S, then `finished` or `interrupted` (Ctrl-C, SIGTERM) with its wall time, so every
    sitting is listed even when it did not end well (a SIGKILL leaves it `running` with a dead pid)."""

    def __init__(self, out: Path, target: str, command: str, jobs: int):
        self.path, self.out, self.t0 = out / "reproduce.json", out, time.perf_counter()
        self.entry = {"target": target, "command": command, "wall_time_s": 0.0, "jobs": jobs, "finished": None, "trials_trained": None,
                      "status": "running", "pid": os.getpid(), "started": _now()}
        self._stop = threading.Event()
        self._update()
        self._beat = threading.Thread(target=self._heartbeat, name="reproduce-json-heartbeat", daemon=True)
        self._beat.start()

    def _update(self, top: dict | None = None) -> list[dict]:
        with _locked(self.out):
            info = read_run_info(self.path)
            history = command_history(info)
            mine = next((i for i, h in enumerate(history) if h.get("pid") == self.entry["pid"] and h.get("started") == self.entry["started"]), None)
            self.entry["wall_time_s"] = round(time.perf_counter() - self.t0, 1)
            if mine is None:
                history.append(dict(self.entry))
            else:
                history[mine] = dict(self.entry)
            atomic_write_json(self.path, {**{k: v for k, v in info.items() if k != "history"}, **(top or {}), "history": history})
            return history

    def _heartbeat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            try:
                self._update()
            except (OSError, ConfigError):  # a full disk or a file broken meanwhile: the end of the command says so
                pass

    def end(self, status: str, trials_trained: int, profiles_made: int, top: dict | None = None) -> list[dict]:
        self._stop.set()
        self._beat.join()
        self.entry.update(status=status, finished=_now(), trials_trained=trials_trained, profiles_made=profiles_made)
        return self._update(top)


def _newly_finished(specs, before: set[str]) -> int:
    return sum(1 for s in specs if s.trial_id not in before and status_of(s) == "finished")


def reproduce(args) -> int:
    check_counts(args)
    from . import layout

    jobs = args.jobs or os.cpu_count() or 1
    harness_config.check_budget(args.budget)
    harness_config.refuse_owned(args.overrides, owned_keys(args.target, args.budget))
    check_scheduler(args.backend, args.scheduler)
    out = Path(args.out) if args.out else layout.default_out(args.budget)
    layout.check_out(out, args.budget)
    check_out_path(out)
    previous = read_run_info(out / "reproduce.json")
    targets = [args.target]
    n_trials = trial_count(args.target, args.budget, args.seeds)
    if n_trials > 200:
        print(f"composing and checking {n_trials} trials before any work (~{n_trials * 0.3 / 60:.0f} min)", file=sys.stderr, flush=True)
    specs = expand(targets, args.budget, out, args.seeds, args.overrides)  # composes and validates every trial
    to_run = [sp for sp in specs if not args.only or any(fnmatch.fnmatchcase(sp.trial_id, pat) for pat in args.only)]
    if args.only and not to_run:
        raise ConfigError(f"--only={' '.join(args.only)!r}: matches no trial; trial ids look like {specs[0].trial_id if specs else 'fig2/hopper/td3/seed0'}")
    for device in sorted({s.config["device"] for s in specs}):
        resolve_device(device)  # device=cuda without a GPU: one line now, not one failure per trial
    do_table1 = args.target in ("table1", "all")
    if do_table1:
        _table1_specs(args.budget, out, args.overrides)  # validate before any work
    # fig2 and fig3 share runs (fig3's N=10 and DBDDPG are fig2's on the same env): either command copies the other's
    sources = [] if args.target not in ("fig2", "fig3") else expand(["fig3" if args.target == "fig2" else "fig2"], args.budget, out,
                                                                    args.seeds, args.overrides)
    if not args.report_only:
        check_parallel_memory(to_run, jobs, args.backend)
    if args.dry_run:
        return dry_run(to_run, sources, args.budget, jobs, do_table1)
    if not args.report_only:  # before any work: never mix in, or overwrite, runs of another config
        refuse_stale(specs)
        if do_table1:
            run_table1(args.budget, out, args.overrides, report_only=True)
        layout.claim_out(out, args.budget)
    command = "python -m harness " + shlex.join(sys.argv[1:]) if sys.argv[1:] else "reproduce"
    if args.report_only:  # --report-only claims no wall time (nothing ran); it reads the profiles on disk, of another config too
        run_info = {**{k: previous[k] for k in ("budget", "jobs", "backend", "device") if k in previous}, "command": command,
                    "history": command_history(previous)}
        results, profiles = [], run_table1(args.budget, out, args.overrides, True, refuse_stale=False) if do_table1 else {}
    else:
        run_info, results, profiles = train(args, out, specs, to_run, sources, jobs, do_table1, command)
    return write_reports(args.budget, out, specs, run_info, results, profiles if do_table1 else None)


def dry_run(specs, sources, budget: str, jobs: int, do_table1: bool) -> int:
    """List the trials, their status and a measured estimate of the wall time; run nothing, write nothing. The estimate
    counts the steps left to train: from a resumable (or running) run's checkpoint on, and warm-up steps (random actions, no
    update) as free."""
    from .rundir import checkpoint_step

    costs = estimate_seconds(specs)
    _, twins = dedupe([s for s in specs if status_of(s) != "finished"], [*sources, *specs])
    total = 0.0
    print(f"{len(specs)} trials at budget {budget}, {jobs} parallel jobs:")
    for s in specs:
        status, begin, note = status_of(s), 0, ""
        if status in ("resumable", "running") and (begin := checkpoint_step(s.run_dir) or 0):
            note = f" (from its checkpoint at step {begin:,})"
        sec = costs[(s.variant, s.env)] * max(0, int(s.config["total_steps"]) - max(begin, int(s.config["start_steps"])))
        if s.trial_id in twins:
            status, sec = f"copy       = {twins[s.trial_id][0].trial_id}", 0.0
        sec = 0.0 if status == "finished" else sec
        total += sec
        print(f"  {s.trial_id:60s} {status:10s} ~{sec / 60:6.1f} min{note}")
    if do_table1:
        print("  + table1 profiles (sequential)")
    print(f"estimated wall time: ~{total / jobs / 60:.1f} min for the trials (measured per-iteration cost x steps left to train "
          f"after the warm-up / jobs; evaluations add ~10-20%)")
    load = os.getloadavg()[0]
    if load > 0.5:
        print(f"note: measured with a load average of {load:.1f} on {os.cpu_count()} cores: other work slowed the probe, "
              "so the estimate is high", flush=True)
    return 0


def train(args, out: Path, specs, to_run, sources, jobs: int, do_table1: bool, command: str) -> tuple[dict, list[dict], dict]:
    """Train the trials (and profile Table 1's variants), recorded in reproduce.json from start to end. Ctrl-C and SIGTERM
    record the sitting as interrupted, with what it finished, then propagate."""
    from .train import sigterm_interrupts

    table1_dir = out / "runs" / "table1"
    profiles_before = len(list(table1_dir.glob("*/profile*.json")))
    finished_before = {s.trial_id for s in to_run if status_of(s) == "finished"}
    sitting = Sitting(out, args.target, command, jobs)
    device = specs[0].config["device"] if specs else "cpu"
    try:
        with sigterm_interrupts():
            results = run_trials(to_run, jobs, args.backend, args.scheduler, sources=sources)  # the report covers every trial
            profiles = run_table1(args.budget, out, args.overrides, False) if do_table1 else {}
    except KeyboardInterrupt:
        sitting.end("interrupted", _newly_finished(to_run, finished_before), len(list(table1_dir.glob("*/profile*.json"))) - profiles_before)
        raise
    profiles_made = len(list(table1_dir.glob("*/profile*.json"))) - profiles_before
    wall = time.perf_counter() - sitting.t0
    top = {"budget": args.budget, "jobs": jobs, "backend": args.backend, "device": device, "wall_time_s": wall, "command": command}
    history = sitting.end("finished", sum(1 for r in results if r["seconds"] > 0), profiles_made, top)
    return {**top, "history": history}, results, profiles  # the history: every training command of this --out, for the reports


def write_reports(budget: str, out: Path, specs, run_info: dict, results: list[dict], profiles: dict | None) -> int:
    """Every report the target's runs feed (`profiles`: Table 1's, None when not a target), from the run directories."""
    by_exp = {name: [s for s in specs if s.experiment == name] for name in {*TARGETS["all"], "precision", "explore"}}
    written = [r.render(by_exp, profiles, budget, out, run_info) for r in report.REPORTS.values() if r.wanted(by_exp, profiles)]
    failed = [r for r in results if r["status"] != "finished"]
    for r in failed:
        print(f"FAILED {r['trial_id']}: {r['error']}", file=sys.stderr)
    print("report written: " + ", ".join(str(p) for p in written), flush=True)
    return 1 if failed else 0
