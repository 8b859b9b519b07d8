"""`reports/bench.md` and `figures/bench_scaling.png` from one `python -m harness bench` result: `render(result)` draws and
formats (no file I/O), `bench_report` writes what it returned with the reports' one writer.

The goals, the series over N, the baseline column and the bf16 pairs are data: the result's `spec`, the
`conf/bench/cases.yaml` it was measured with (a result written before the bench kept it: the shipped file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .spec import Rendered


def _spec(result: dict) -> dict:
    from ..bench import bench_spec, check_spec

    return check_spec(result["spec"]) if result.get("spec") is not None else bench_spec()


def _by_case(result: dict) -> dict[str, dict]:
    return {r["case"]: r for r in result["rows"]}


def goal_rows(result: dict) -> list[tuple[str, float, float, str]]:
    rows = _by_case(result)
    out = []
    for g in _spec(result)["goals"]:
        desc, num, den, bound, key = g["what"], g["case"], g["over"], g["bound"], g["time"]
        if num not in rows or (den is not None and den not in rows):
            out.append((desc, np.nan, bound, "not measured in this run"))
            continue
        value = rows[num][key]["median"] / (rows[den][key]["median"] if den else 1.0)
        out.append((desc, value, bound, "met" if value <= bound else "NOT met"))
    return out


def ratio_lines(result: dict) -> list[str]:
    lines = ["", "goal                                                  measured   bound   verdict"]
    for desc, value, bound, verdict in goal_rows(result):
        lines.append(f"{desc:52s} {value:9.3f} {bound:7.2f}   {verdict}")
    return lines


def _series(result: dict, prefix: str, key: str) -> tuple[list[int], list[float]]:
    pts = sorted((int(r["case"].split("=")[1]), r[key]["median"]) for r in result["rows"]
                 if r["case"].startswith(prefix) and not r["case"].endswith("bf16"))
    return [p[0] for p in pts], [p[1] for p in pts]


def _fit(ns: list[int], ys: list[float], degree: int) -> tuple[np.ndarray, float]:
    """Least-squares polynomial in N and its R^2."""
    coef = np.polyfit(ns, ys, degree)
    pred = np.polyval(coef, ns)
    ss_res, ss_tot = float(np.sum((np.array(ys) - pred) ** 2)), float(np.sum((np.array(ys) - np.mean(ys)) ** 2))
    return coef, 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0


def _prefixes(result: dict) -> list[tuple[str, str, dict]]:
    """(label prefix of its cases, series name, the series) of every series over N."""
    return [(f"{name} {s['letter']}=", name, s) for name, s in _spec(result)["series"].items()]


def scaling_lines(result: dict) -> list[str]:
    lines = []
    for prefix, name, _ in _prefixes(result):
        for key, what in (("training_ms", "training"), ("inference_ms", "inference")):
            ns, ys = _series(result, prefix, key)
            if len(ns) < 3:
                continue
            (b, a), r2_lin = _fit(ns, ys, 1)
            (c2, c1, c0), r2_quad = _fit(ns, ys, 2)
            n_max = max(ns)
            share = c2 * n_max**2 / float(np.polyval([c2, c1, c0], n_max))  # the N^2 term's part of the fitted cost at the largest N
            reading = "linear" if abs(share) < 0.1 else "superlinear" if share > 0 else "sublinear"
            lines.append(f"| {name} | {what} | {a:.3f} + {b:.3f} N | {r2_lin:.4f} | {c2:+.5f} | {r2_quad:.4f} | "
                         f"{100 * share:+.0f}% | {reading} |")
    if not lines:
        return []
    return ["| algorithm | time | linear fit (ms) | R^2 linear | N^2 coefficient of a quadratic fit | R^2 quadratic "
            "| N^2 term at the largest N | reading |", "|---|---|---|---|---|---|---|---|", *lines]


def _floor_rates(floored: list[dict]) -> tuple[str, float]:
    """(the matmul rates the floors assume, per precision; the env step alone in ms)."""
    f32 = [r["floor"] for r in floored if not r["case"].endswith("bf16")]
    f16 = [r["floor"] for r in floored if r["case"].endswith("bf16")]
    rates = ", ".join(f"{name} {np.median([f['gemm_gflops'] for f in fs]):.0f} GFLOP/s" for name, fs in (("fp32", f32), ("bf16", f16)) if fs)
    return rates, float(np.median([f["env_step_ms"] for f in (f32 or f16)]))


def _floor_row(r: dict) -> str:
    f, t, i = r["floor"], r["training_ms"]["median"], r["inference_ms"]["median"]
    return (f"| {r['case']} | {f['update_gflop']:.3f} | {f['training_ms']:.3f} | {t:.3f} | {t / f['training_ms']:.2f} | "
            f"{f['action_weight_mb']:.3f} | {f['read_gbps']:.0f} | {f['inference_ms']:.4f} | {i:.4f} | "
            f"{i / f['inference_ms']:.1f} | {f['env_step_in_loop_ms']:.3f} |")


def floor_lines(result: dict) -> list[str]:
    """How far each case is from what this machine cannot go below (`harness.bench.floor_of`)."""
    floored = [r for r in result["rows"] if r.get("floor")]
    if not floored:
        return []
    rates, env_alone = _floor_rates(floored)
    return ["", "## How close to this machine's limit", "",
            "An estimate of the floor no implementation could go much below on this core, from what each case asks of it, "
            "measured in the case's own process (round 1). Training floor = the env step alone + the update's matmul FLOPs (torch.profiler's count, "
            f"forward and backward) at the best rate this core reaches on a 256 x 256 x 256 matmul ({rates}). Inference "
            "floor = the bytes of every weight matrix a greedy action multiplies by, read at the rate this core streams a "
            "buffer that size (from L2 when it fits, else L3). Elementwise work, autograd, the optimiser and Python are left "
            f"out, so the floors are lower bounds in practice, not targets. The env step alone takes {env_alone:.3f} ms; inside the "
            "training loop, after each update has evicted the simulator's data, it takes longer (last column). The matmul FLOPs "
            "are the update's alone (not the iteration's action).", "",
            "| case | matmul GFLOP / update | training floor ms | measured | x floor | weights read / action (MB) | read GB/s "
            "| inference floor ms | measured | x floor | env step in the loop ms |",
            "|---|---|---|---|---|---|---|---|---|---|---|", *[_floor_row(r) for r in floored]]


def figure(result: dict):
    from .figures import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    series, lines = _prefixes(result), _spec(result)["lines"]
    for ax, key, title in ((axes[0], "training_ms", "training: ms per iteration"), (axes[1], "inference_ms", "inference: ms per action")):
        for prefix, name, s in series:
            ns, ys = _series(result, prefix, key)
            if ns:
                ax.plot(ns, ys, "o-", color=s["color"], label=f"{name} ({s['letter']} heads)")
        rows = _by_case(result)
        for case, style in lines.items():
            if case in rows:
                ax.axhline(rows[case][key]["median"], color="0.4", linestyle=style, label=case)
        ax.set_xlabel(" or ".join(f"{s['letter']} ({name})" for _, name, s in series))
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(f"{result['env']}, {result['threads']} thread(s), {result['device']}: median of {result['repeats']} blocks", fontsize=9)
    return fig


def _header(result: dict) -> list[str]:
    v = result["versions"]
    acting = "; ".join(f"{name}: {s['acting']}" for _, name, s in _prefixes(result))
    return ["# Speed: training and inference cost per algorithm, beside Stable-Baselines3", "",
            f"- command: `python -m harness bench` ({result['iterations']} iterations and {result['actions']} actions per block; "
            f"{result['repeats']} rounds, each measuring every case once in its own process, one process at a time)",
            f"- env `{result['env']}`; {result['threads']} torch thread(s); device `{result['device']}`",
            f"- machine: {result['cpu']}, {result['machine']['cores']} cores",
            f"- commit `{result['commit']}`; torch {v.get('torch')}, numpy {v.get('numpy')}; stable-baselines3 {result['sb3'] or 'not installed'}",
            f"- bench wall time: {result['wall_time_s'] / 60:.1f} min", "",
            "Training = one env step + one update (the Table 1 protocol); inference = one greedy action for one state "
            f"({acting}). Figures are the median of the block means; "
            "the range is the min and max block mean. The machine is shared, so compare ratios within this run only; "
            "the rounds spread a burst of outside load over many cases instead of all blocks of one.", ""]


def _cases(result: dict) -> list[str]:
    baseline_case = _spec(result)["baseline"]
    baseline = _by_case(result).get(baseline_case, {}).get("training_ms", {}).get("median")
    lines = [f"| case | training ms/iter | range | x {baseline_case} | inference ms/action | range |", "|---|---|---|---|---|---|"]
    for r in result["rows"]:
        t, i = r["training_ms"], r["inference_ms"]
        ratio = f"{t['median'] / baseline:.2f}" if baseline else "n/a"
        lines.append(f"| {r['case']} | {t['median']:.3f} | {t['min']:.3f}-{t['max']:.3f} | {ratio} | {i['median']:.4f} | {i['min']:.4f}-{i['max']:.4f} |")
    lines += ["", "## Goals (ratios from this run)", "", "| goal | measured | bound | verdict |", "|---|---|---|---|"]
    for desc, value, bound, verdict in goal_rows(result):
        lines.append(f"| {desc} | {'n/a' if not np.isfinite(value) else f'{value:.3f}'} | {bound:g} | {verdict} |")
    return lines


def _bf16(result: dict) -> list[str]:
    rows = _by_case(result)
    bf = [(c, f"{c} bf16") for c in _spec(result)["bf16"] if c in rows and f"{c} bf16" in rows]
    if not bf:
        return []
    lines = ["", "## bf16 autocast speed-up (training)", "", "| case | fp32 ms | bf16 ms | speed-up |", "|---|---|---|---|"]
    for a, b in bf:
        fa, fb = rows[a]["training_ms"]["median"], rows[b]["training_ms"]["median"]
        lines.append(f"| {a} | {fa:.3f} | {fb:.3f} | {fa / fb:.2f}x |")
    return lines


def _scaling(result: dict) -> list[str]:
    scale = scaling_lines(result)
    if not scale:
        return []
    expect = "; ".join(s["expect"] for _, _, s in _prefixes(result))
    return ["", "## Scaling with the number of heads", "",
            f"{expect}. The last columns say how "
            "much of the fitted cost at the largest N the N^2 term carries (under 10%: linear in this range). For one "
            "state, reading the K heads' weights (linear in K) can outweigh the K x K arithmetic on a CPU.", "", *scale]


def _ops(result: dict) -> list[str]:
    profiled = [r for r in result["rows"] if r.get("ops")]
    if not profiled:
        return []
    lines = ["", "## Where the time goes (`--ops`)", "",
             "The costliest aten operators per update and per action under torch.profiler, run after the timed blocks "
             "(self CPU time; the profiler's own overhead inflates the small operators).", ""]
    for r in profiled:
        for what, ops in r["ops"].items():
            cells = ", ".join(f"{o['op'].removeprefix('aten::')} {o['us']:.0f} us ({100 * o['share']:.0f}%, {o['calls']:g}x)" for o in ops)
            lines.append(f"- {r['case']}, per {what}: {cells}")
    return lines


FIGURE = "figures/bench_scaling.png"


def _sb3_note(result: dict) -> str:
    """How SB3 is timed, with the widths and batch of each of its cases (the result's, else `conf/bench/sb3.yaml`)."""
    from ..bench import sb3_cases

    cases = result.get("sb3_cases") or sb3_cases()
    widths = "; ".join(f"{label}: {'-'.join(str(w) for w in c['net_arch'])}, batch {c.get('batch_size', 'as SB3 sets it')}" for label, c in cases.items())
    return ("SB3 is timed with `learn()` (its env step, action, buffer and one gradient step per iteration) and "
            f"`predict(deterministic=True)`, with the same widths and batch as ours ({widths}; {_spec(result)['sb3_note']}).")


def render(result: dict) -> Rendered:
    lines = [*_header(result), *_cases(result), *floor_lines(result), *_bf16(result), *_scaling(result), *_ops(result),
             "", f"![scaling]({FIGURE})", "", _sb3_note(result), ""]
    return Rendered("\n".join(lines), {FIGURE: figure(result)})


def bench_report(result: dict, out: Path) -> Path:
    from .writer import write

    return write(Path(out), [("bench", render(result))])[0]
