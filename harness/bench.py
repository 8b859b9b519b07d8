"""`python -m harness bench`: training-iteration and inference cost per algorithm, N and precision, beside SB3.

Each measurement runs in a freshly spawned process, one at a time (cases never share a core or a process), with
the Table 1 protocol of `harness.profile`: a block of `iterations` training iterations (one env step + one
update) and of `actions` greedy actions on random states. The run makes `repeats` rounds, each measuring
every case once, so a burst of load from a neighbour on a shared machine lands on one block of many cases
rather than on every block of one case. A case's figure is the median of its block means; the spread is
the min and max block mean. Our cases, the series over N, the bf16 cases and the report's goals are data
(`conf/bench/cases.yaml`: nothing here names an algorithm). When `stable-baselines3` is installed its TD3 and DDPG
(`conf/bench/sb3.yaml`) are timed the same way in the same rounds (`learn` for the iterations, `predict` for the actions). Round 1 also measures each case's
floor in its own process (`floor_of`): an estimate of what no implementation could go much below on this core,
so that the report can say how close to the machine's limit each case runs.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import yaml

from .config import CONF_DIR, ConfigError

SB3_CASES = CONF_DIR / "bench" / "sb3.yaml"  # the Stable-Baselines3 reference cases: label, SB3 class, its settings
OUR_CASES = CONF_DIR / "bench" / "cases.yaml"  # our cases, the series over N, the bf16 cases, the report's goals


def sb3_cases() -> dict[str, dict]:
    """{label: {"class": a stable_baselines3 class name, "net_arch": hidden widths, other keyword arguments}}, in the
    file's order (`conf/bench/sb3.yaml`)."""
    return yaml.safe_load(SB3_CASES.read_text())["cases"]


SERIES_KEYS = ("overrides", "key", "letter", "acting", "expect", "color")
GOAL_KEYS = ("what", "case", "over", "bound", "time")
TIMES = ("training_ms", "inference_ms")


def _spec_error(path: Path, key: str, allowed: str) -> ConfigError:
    return ConfigError(f"{path}: {key}: allowed is {allowed}")


def _overrides_ok(v) -> bool:
    return isinstance(v, list) and all(isinstance(o, str) and "=" in o for o in v)


def _check_series(path: Path, series) -> None:
    if not isinstance(series, dict):
        raise _spec_error(path, "series", "a mapping of label -> {" + ", ".join(SERIES_KEYS) + "}")
    for label, s in series.items():
        if not isinstance(s, dict) or sorted(s) != sorted(SERIES_KEYS):
            raise _spec_error(path, f"series.{label}", "a mapping with exactly the keys " + ", ".join(SERIES_KEYS))
        if not _overrides_ok(s["overrides"]) or not all(isinstance(s[k], str) and s[k] for k in SERIES_KEYS[1:]):
            raise _spec_error(path, f"series.{label}", "overrides a list of key=value, every other key a non-empty string")


def _goal_ok(g: dict) -> bool:
    texts = isinstance(g["what"], str) and isinstance(g["case"], str) and (g["over"] is None or isinstance(g["over"], str))
    return texts and isinstance(g["bound"], (int, float)) and not isinstance(g["bound"], bool) and g["time"] in TIMES


def _check_goals(path: Path, goals) -> None:
    if not isinstance(goals, list):
        raise _spec_error(path, "goals", "a list of {" + ", ".join(GOAL_KEYS) + "}")
    for i, g in enumerate(goals):
        if not (isinstance(g, dict) and sorted(g) == sorted(GOAL_KEYS) and _goal_ok(g)):
            raise _spec_error(path, f"goals[{i}]", "{what: text, case: a label, over: a label or null, bound: a number, "
                              f"time: {' or '.join(TIMES)}}}")


def _check_bf16(path: Path, spec: dict) -> None:
    if not isinstance(spec["bf16"], list) or not all(isinstance(c, str) for c in spec["bf16"]):
        raise _spec_error(path, "bf16", "a list of labels")
    for c in spec["bf16"]:
        _overrides_of(spec, c, path)


def check_spec(spec, path: Path = OUR_CASES) -> dict:
    """`conf/bench/cases.yaml`'s content, every key checked (one line naming the file, the key and what is allowed)."""
    keys = ("cases", "series", "bf16", "baseline", "lines", "goals", "sb3_note")
    if not isinstance(spec, dict) or sorted(spec) != sorted(keys):
        raise _spec_error(path, "its top level", "a mapping with exactly the keys " + ", ".join(keys))
    if not isinstance(spec["cases"], dict) or not all(_overrides_ok(v) for v in spec["cases"].values()):
        raise _spec_error(path, "cases", "a mapping of label -> a list of key=value overrides")
    _check_series(path, spec["series"])
    _check_bf16(path, spec)
    if not isinstance(spec["lines"], dict) or not all(isinstance(v, str) for v in spec["lines"].values()):
        raise _spec_error(path, "lines", "a mapping of label -> a matplotlib line style")
    _check_goals(path, spec["goals"])
    if not isinstance(spec["baseline"], str) or not isinstance(spec["sb3_note"], str):
        raise _spec_error(path, "baseline and sb3_note", "strings")
    return spec


def bench_spec(path: Path = OUR_CASES) -> dict:
    """The bench's cases and the report's goals and series, checked (`check_spec`)."""
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{path}: not readable as yaml ({str(e).splitlines()[0]})") from None
    return check_spec(spec, path)


def series_label(label: str, letter: str, n: int) -> str:
    return f"{label} {letter}={n}"


def _overrides_of(spec: dict, label: str, path: Path = OUR_CASES) -> list[str]:
    """The overrides of a case's label: one of `cases`, or `<series> <letter>=<n>` of a series."""
    if label in spec["cases"]:
        return list(spec["cases"][label])
    for name, s in spec["series"].items():
        prefix = f"{name} {s['letter']}="
        if label.startswith(prefix) and label[len(prefix):].isdigit() and int(label[len(prefix):]) >= 1:
            return [*s["overrides"], f"{s['key']}={int(label[len(prefix):])}"]
    raise _spec_error(path, f"bf16: {label!r}", "a label of cases, or <series> <letter>=<n> of a series")


def _summary(block_means_ms: list[float]) -> dict:
    means = np.asarray(block_means_ms)
    return {"median": float(np.median(means)), "min": float(means.min()), "max": float(means.max()), "blocks": [float(m) for m in means]}


def bench_case(cfg: dict, iterations: int, actions: int, ops: int = 0, floors: bool = False) -> dict:
    """One block of one case: mean ms per training iteration and per action (and, with `ops`, its operator profile;
    with `floors`, the machine's floor for both, measured in this process: `floor_of`)."""
    from .profile import profile_config

    res = profile_config(cfg, iterations, actions, raw=True, ops=ops, work=floors)
    out = {"training_ms": float(res["train_s"].mean() * 1e3), "inference_ms": float(res["infer_s"].mean() * 1e3)}
    if ops:
        out["ops"] = res["ops"]
    if floors:
        out["floor"] = floor_of(res["work"], res["env_step_alone_ms"], res["env_step_ms"], cfg.get("precision", "fp32"))
    return out


def _best_s(fn, calls: int, blocks: int = 5) -> float:
    """The fastest of `blocks` timed blocks, per call: the machine's rate with as little outside load as it saw."""
    fn()
    best = np.inf
    for _ in range(blocks):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t) / calls)
    return best


def floor_of(work: dict, env_step_ms: float, env_step_in_loop_ms: float, precision: str) -> dict:
    """An estimate of what no implementation of this case could go below on this core, from what it asks of the
    machine (`work`).

    Training: the env step (measured alone, during the random warm-up; `env_step_in_loop_ms` is the same step inside
    the timed iterations, where each update has evicted the simulator's data) plus the update's matmul FLOPs at the rate this
    core reaches on a 256 x 256 x 256 matmul in the case's precision. Inference: the bytes of weights an action reads,
    at the rate this core reads a buffer that size (from L2 when it fits there, else from L3). Elementwise work,
    autograd, the optimiser and Python are left out, so the floors sit below any real implementation; they are
    estimates, not strict bounds (a larger matmul can beat the 256^3 rate; a small buffer's read includes one call's
    overhead).
    """
    import torch

    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    a, b = torch.randn(256, 256).to(dtype), torch.randn(256, 256).to(dtype)
    gemm_gflops = 2 * 256**3 / _best_s(lambda: torch.mm(a, b), 100) / 1e9
    buffer = torch.ones(max(1, int(work["action_weight_mb"] * 1e6 / 4)))
    read_gbps = buffer.numel() * 4 / _best_s(buffer.sum, 200) / 1e9
    return {**work, "env_step_ms": env_step_ms, "env_step_in_loop_ms": env_step_in_loop_ms, "gemm_gflops": gemm_gflops, "read_gbps": read_gbps,
            "training_ms": env_step_ms + work["update_gflop"] / gemm_gflops * 1e3,
            "inference_ms": work["action_weight_mb"] / 1e3 / read_gbps * 1e3}


def op_lines(label: str, tables: dict) -> list[str]:
    """`--ops`: where an update's and an action's CPU time goes, operator by operator."""
    lines = []
    for what, rows in tables.items():
        lines.append(f"    {label}, per {what} (torch.profiler, aten self CPU time; profiler overhead inflates small ops):")
        lines += [f"      {r['op']:32s} {r['us']:9.1f} us  {100 * r['share']:5.1f}%  {r['calls']:5.1f} calls" for r in rows]
    return lines


def bench_sb3(case: dict, env_id: str, iterations: int, actions: int, threads: int, seed: int = 0, device: str = "cpu") -> dict:
    """One block of one SB3 case (`case`: a value of `sb3_cases()`) on `device` (the bench's --device, as our cases'): mean ms
    per `learn` iteration and per `predict`."""
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    import stable_baselines3 as sb3
    import torch

    from .envs import make_env

    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)  # the same floating-point mode as our cases
    env = make_env(env_id)
    opts = dict(case)
    net_arch = opts.pop("net_arch")
    cls = getattr(sb3, opts.pop("class"))
    model = cls("MlpPolicy", env, policy_kwargs={"net_arch": net_arch}, learning_starts=1000, train_freq=1, gradient_steps=1,
                buffer_size=100_000, seed=seed, device=device, verbose=0, **opts)
    model.learn(1000 + 20)  # warm-up: 1000 random steps, then 20 untimed updates
    t = time.perf_counter()
    model.learn(iterations, reset_num_timesteps=False)
    train = (time.perf_counter() - t) / iterations
    rng = np.random.default_rng(0)
    low, high = np.maximum(env.observation_space.low, -1.0), np.minimum(env.observation_space.high, 1.0)
    states = rng.uniform(low, high, (actions, env.observation_space.shape[0])).astype(np.float32)
    t = time.perf_counter()
    for s in states:
        model.predict(s, deterministic=True)
    infer = (time.perf_counter() - t) / actions
    env.close()
    return {"training_ms": train * 1e3, "inference_ms": infer * 1e3, "version": sb3.__version__}


def cases(n_values: list[int], precisions: list[str], spec: dict | None = None) -> list[tuple[str, list[str]]]:
    """(label, overrides) of every case of `spec` (default: `conf/bench/cases.yaml`): its cases, each series over the N
    values, and its bf16 cases where asked."""
    spec = bench_spec() if spec is None else spec
    out = [(label, list(ov)) for label, ov in spec["cases"].items()]
    for name, s in spec["series"].items():
        out += [(series_label(name, s["letter"], n), [*s["overrides"], f"{s['key']}={n}"]) for n in n_values]
    if "bf16" in precisions:
        out += [(f"{label} bf16", [*_overrides_of(spec, label), "precision=bf16"]) for label in spec["bf16"]]
    if "fp32" not in precisions:
        out = [c for c in out if c[0].endswith("bf16")]
    return out


BOUNDS = {"iterations": 1_000_000, "actions": 1_000_000, "repeats": 100, "threads": 1024}  # a typo is refused, not run for days


def run_bench(args) -> int:
    from . import config as harness_config
    from . import provenance

    n_values, precisions = _checked_args(args)
    spec = bench_spec()
    todo = cases(n_values, precisions, spec)
    base = [f"env={args.env}", f"threads={args.threads}", f"device={args.device}", "seed=0", *args.overrides]
    configs = [(label, harness_config.to_container(harness_config.load([*ov, *base]))) for label, ov in todo]  # all checked first
    env_id = configs[0][1]["env"]["id"]
    sb3 = None if args.no_sb3 else _sb3_version()
    t0 = time.perf_counter()
    jobs = _jobs(configs, bool(sb3) and "fp32" in precisions)
    blocks, extra = _measure_rounds(jobs, env_id, args)
    rows = [{"case": label, "kind": kind, **{k: _summary(v) for k, v in blocks[label].items()}, **extra[label]} for label, kind, _ in jobs]
    print("\n".join(f"  {r['case']:22s} train {r['training_ms']['median']:8.3f} ms/iter   infer {r['inference_ms']['median']:7.4f} ms/action  "
                    f"(median of {args.repeats} rounds)" for r in rows))
    result = {"rows": rows, "env": env_id, "iterations": args.iterations, "actions": args.actions, "repeats": args.repeats,
              "threads": args.threads, "device": args.device, "sb3": sb3, "commit": provenance.git_commit(),
              "versions": provenance.versions(), "machine": provenance.machine(args.device), "cpu": provenance.cpu_model(),
              "wall_time_s": time.perf_counter() - t0, "spec": spec, "sb3_cases": sb3_cases()}
    _write(result, Path(args.out))
    return 0


def _checked_args(args) -> tuple[list[int], list[str]]:
    """(N values, precisions) of the command, every argument checked before any timing; a bad one is one line naming it."""
    from . import config as harness_config

    if args.ops < 0:
        raise ConfigError(f"--ops={args.ops}: allowed is a whole number >= 0 (0 = no operator profile)")
    for key, high in BOUNDS.items():
        if not 1 <= getattr(args, key) <= high:
            raise ConfigError(f"--{key}={getattr(args, key)}: allowed is a whole number from 1 to {high}")
    harness_config.check_device(args.device)  # before any timing: no GPU, or a CUDA index this machine lacks
    return _n_values(args.n), _precisions(args.precision)


def _n_values(text: str) -> list[int]:
    """`--n`: the distinct whole numbers >= 1 of a comma-separated list, in increasing order."""
    try:
        n_values = sorted({int(v) for v in text.split(",")})
    except ValueError:
        raise ConfigError(f"--n={text!r}: allowed is a comma-separated list of whole numbers >= 1, e.g. 1,2,5,10,20") from None
    if not n_values or n_values[0] < 1:
        raise ConfigError(f"--n={text!r}: allowed is a comma-separated list of whole numbers >= 1")
    return n_values


def _precisions(text: str) -> list[str]:
    """`--precision`: fp32, bf16 or both, comma-separated."""
    precisions = text.split(",")
    if not precisions or any(p not in ("fp32", "bf16") for p in precisions):
        raise ConfigError(f"--precision={text!r}: allowed are fp32, bf16 or fp32,bf16")
    return precisions


def _sb3_version() -> str | None:
    """stable-baselines3's version, or None (and a line saying its columns are skipped) where it is not installed."""
    try:
        import stable_baselines3
    except ImportError:
        print("stable-baselines3 is not installed (pip install -e '.[bench]'): SB3 columns skipped")
        return None
    return stable_baselines3.__version__


def _jobs(configs: list[tuple[str, dict]], with_sb3: bool) -> list[tuple[str, str, dict]]:
    """(label, kind, what to time) of every case, in the order a round measures them: SB3's reference cases first
    (`sb3_cases`, when `with_sb3`), then ours."""
    jobs = [(label, "ours", cfg) for label, cfg in configs]
    if with_sb3:
        jobs = [*((label, "sb3", case) for label, case in sb3_cases().items()), *jobs]
    return jobs


def _measure(kind: str, what: dict, round_: int, env_id: str, args) -> dict:
    """One block of one case in a fresh process; round 0 of our cases also profiles the operators (`--ops`) and measures
    the floors."""
    from .isolate import in_fresh_process

    if kind == "sb3":
        return in_fresh_process(bench_sb3, what, env_id, args.iterations, args.actions, args.threads, 0, args.device, threads=args.threads)
    return in_fresh_process(bench_case, what, args.iterations, args.actions, args.ops if round_ == 0 else 0,
                            round_ == 0, threads=args.threads)


def _measure_rounds(jobs: list[tuple[str, str, dict]], env_id: str, args) -> tuple[dict, dict]:
    """`args.repeats` rounds, each measuring every case once: ({label: {"training_ms": [block means], "inference_ms":
    [...]}}, {label: whatever else its blocks returned (ops, floor, version)})."""
    from tqdm.auto import tqdm

    blocks = {label: {"training_ms": [], "inference_ms": []} for label, _, _ in jobs}
    extra = {label: {} for label, _, _ in jobs}
    bar = tqdm(total=len(jobs) * args.repeats, desc="bench", unit="block")
    for round_ in range(args.repeats):  # rounds: every case once per round
        for label, kind, what in jobs:
            res = _measure(kind, what, round_, env_id, args)
            for key in ("training_ms", "inference_ms"):
                blocks[label][key].append(res.pop(key))
            extra[label].update(res)
            bar.update()
            bar.write(f"  round {round_ + 1}/{args.repeats}  {label:22s} train {blocks[label]['training_ms'][-1]:8.3f} ms/iter   "
                      f"infer {blocks[label]['inference_ms'][-1]:7.4f} ms/action")
            if res.get("ops"):
                bar.write("\n".join(op_lines(label, res["ops"])))
    bar.close()
    return blocks, extra


def _write(result: dict, out_arg: Path) -> None:
    """bench.json and the report in the claimed output folder; prints the ratios and where the report is."""
    from . import layout
    from .io import atomic_write_json

    out = layout.claim_out(out_arg, "bench")
    atomic_write_json(out / "bench.json", result)
    from .report.bench import bench_report, ratio_lines

    print("\n".join(ratio_lines(result)))
    path = bench_report(result, out)
    print(f"report written: {path}")
