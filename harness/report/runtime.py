"""Report kind `runtime` (Table 1): each variant's training and inference time, normalised by a reference variant.

Its records are profiles, not trials (`harness.timing`: each variant profiled in its own process, one after another).
Tests a claim may name: `runtime_order` (the paper's order of the metric holds here). A pair counts as ordered when the
means differ by more than four standard errors (the std over the timed samples / sqrt(samples)) and, with several rounds,
when every round orders it the same way; a pair whose order changes between rounds is tied (the machine's drift, not the
code).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from . import figures, header
from .claims import Decision, decide
from .sections import note_lines
from .spec import Records, Rendered, Spec, figure_alt

METRICS = ("training_ms", "inference_ms")
SAMPLES = {"training_ms": "iterations", "inference_ms": "actions"}  # the experiment key that counts each metric's samples


def _rounds(results: dict) -> int:
    return min((len(r.get("rounds") or [r]) for r in results.values()), default=1)


def _pairs(results: dict, key: str, names: list[str], n: int, rounds: int) -> tuple[list, list, dict]:
    """(pairs measured out of the claimed order, pairs too close to order, each variant's mean) over neighbours of `names`."""
    m = {v: results[v][key]["mean"] for v in names}
    se = {v: results[v][key]["std"] / np.sqrt(n) for v in names}
    by_round = {v: [r[key]["mean"] for r in (results[v].get("rounds") or [results[v]])[:rounds]] for v in names}

    def every_round(a: str, b: str, slower: bool) -> bool:  # a slower (faster) than b in every round
        return all((x > y) if slower else (x < y) for x, y in zip(by_round[a], by_round[b]))

    def apart(a: str, b: str) -> float:
        return 4 * np.hypot(se[a], se[b])

    neighbours = list(zip(names, names[1:]))
    flipped = [(a, b) for a, b in neighbours if m[a] > m[b] + apart(a, b) and every_round(a, b, True)]
    tied = [(a, b) for a, b in neighbours if (a, b) not in flipped and
            (abs(m[a] - m[b]) <= apart(a, b) or not (every_round(a, b, True) or every_round(a, b, False)))]
    return flipped, tied, m


def runtime_order(claim, data: tuple[dict, object]) -> Decision:
    """The claim's order (`order`: a mapping in the experiment, variant -> the paper's normalised time) holds here."""
    results, exp = data
    paper = dict(OmegaConf.select(exp, claim.order))
    names = [v for v in sorted(paper, key=paper.get) if v in results]
    head = f"- ({claim.id}) {claim.text}"
    if len(names) < 2:
        return Decision([f"{head}: undecided (not profiled)"])
    flipped, tied, m = _pairs(results, claim.metric, names, int(exp[SAMPLES[claim.metric]]), _rounds(results))
    verdict = "contradicted" if flipped else ("undecided" if tied else "supported")
    sym = {pair: ">" for pair in flipped} | {pair: "~" for pair in tied}  # what was measured, pair by pair
    order = f"{names[0]} ({m[names[0]]:.3f} ms)" + "".join(f" {sym.get((a, b), '<')} {b} ({m[b]:.3f} ms)" for a, b in zip(names, names[1:]))
    why = (f"; out of order: {', '.join(f'{a} > {b}' for a, b in flipped)}" if flipped else
           f"; too close to order: {', '.join(f'{a} ~ {b}' for a, b in tied)}" if tied else "")
    return Decision([f"{head} (paper: {' < '.join(names)}): **{verdict}** here: {order}{why}"])


TESTS = {"runtime_order": runtime_order}


def claims_section(results: dict, exp) -> list[str]:
    lines = ["## Claims check", ""]
    rounds = _rounds(results)
    if rounds > 1:
        lines += [f"{rounds} rounds: a pair is ordered only when all {rounds} rounds order it the same way.", ""]
    return lines + decide(exp.get("claims"), TESTS, (results, exp))[0] + [""]


def _protocol(exp) -> str:
    rounds = int(exp.get("rounds") or 1)
    split = (f", in {exp.rounds} rounds (each variant once a round, {-(-int(exp.iterations) // rounds)} iterations "
             f"and {-(-int(exp.actions) // rounds)} actions each; mean: the mean of the round means)" if rounds > 1 else "")
    return (f"- protocol: {exp.iterations} training iterations (one env step + one update, no evaluation; paper: 10,000) "
            f"and {exp.actions} greedy actions on random states (paper: 10,000) per algorithm, on `{exp.env}`, "
            "one process each, run one after another" + split)


def _budget_note(exp, budget: str) -> str:
    return (f"Timing only, at the `{budget}` budget: {exp.iterations:,} training iterations and {exp.actions:,} "
            "actions per algorithm (the paper: 10,000 each). " + ("Too few to rank anything: a check that the code runs."
                                                                 if int(exp.iterations) < 2000 else
                                                                 "Wall-clock ratios on this CPU; the paper's hardware differs."))


def _row(variant: str, results: dict, exp, base: tuple[float, float]) -> str:
    if variant not in results:  # no profile on disk (not profiled yet, or its profile.json deleted): nothing failed
        return f"| {variant} | missing | | | | | |"
    t, i = results[variant]["training_ms"], results[variant]["inference_ms"]
    pt, pi = exp.paper.training.get(variant), exp.paper.inference.get(variant)
    return (f"| {variant} | {t['mean']:.2f} ± {t['std']:.2f} | {t['mean'] / base[0]:.3f} | {'-' if pt is None else pt} "
            f"| {i['mean']:.3f} ± {i['std']:.3f} | {i['mean'] / base[1]:.3f} | {'-' if pi is None else pi} |")


def render(records: Records, spec: Spec) -> Rendered:
    """`records.profiles`: variant -> its merged profile (`harness.timing`), those profiled so far."""
    exp, results = spec.experiment, records.profiles or {}
    ref = exp.reference
    planned = pd.DataFrame({"algo": [s.config["algo"]["name"] for s in records.specs.get(spec.name, [])]})
    extra = [_protocol(exp), *note_lines(exp.get("notes"), planned)]
    parts = [header.block(spec.title, spec.budget, _budget_note(exp, spec.budget), records.context, None, extra,
                          commits=[r.get("commit") for r in results.values()], concurrency="one profile at a time, whatever --jobs says",
                          targets=spec.targets, metas=[r for r in results.values() if isinstance(r, dict)]),
             f"Times are normalised by {ref}, as in the paper. The paper used TensorFlow on unspecified hardware; "
             "only the ratios are comparable.", "",
             "| algorithm | training ms/iter (mean ± std) | training, normalised | paper | inference ms/action (mean ± std) "
             "| inference, normalised | paper |", "|---|---|---|---|---|---|---|"]
    base = tuple(results[ref][k]["mean"] if ref in results else np.nan for k in ("training_ms", "inference_ms"))
    parts += [_row(v, results, exp, base) for v in exp.variants]
    path = f"figures/{spec.output}.png"
    fig = figures.timing_bars(results, list(exp.variants), ref, dict(exp.paper.training), dict(exp.paper.inference))
    parts += ["", f"![{figure_alt(spec.title)}]({path})", "", *claims_section(results, exp)]
    return Rendered("\n".join(parts).rstrip() + "\n", {path: fig})
