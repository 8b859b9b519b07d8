"""`python -m harness bench` reads its cases, and its report its goals, series, baseline and bf16 pairs, from data
(harness/conf/bench/cases.yaml, kept in bench.json as `spec`): a bench of other algorithms is another yaml, and neither
harness/bench.py nor harness/report/bench.py names an algorithm."""

from __future__ import annotations

import ast
import copy
from pathlib import Path

import pytest
import yaml

from algorithms.config import ConfigError
from harness.bench import OUR_CASES, bench_spec, cases, check_spec
from harness.report.bench import goal_rows, render, scaling_lines

ROOT = Path(__file__).resolve().parents[1]

OTHER = {  # a bench of two other algorithms: what the code must take from the data
    "cases": {"Plain": ["algo=plain"]},
    "series": {"Wide": {"overrides": ["algo=wide"], "key": "algo.width", "letter": "W", "acting": "one pass per width",
                        "expect": "Wide should grow linearly in W", "color": "C3"}},
    "bf16": ["Plain", "Wide W=4"],
    "baseline": "Plain",
    "lines": {"Plain": "-."},
    "goals": [{"what": "Wide W=4 over Plain", "case": "Wide W=4", "over": "Plain", "bound": 2.0, "time": "training_ms"},
              {"what": "Wide W=4 inference", "case": "Wide W=4", "over": None, "bound": 0.5, "time": "inference_ms"}],
    "sb3_note": "a note on SB3",
}


def test_the_shipped_spec_gives_the_shipped_cases_in_their_order():
    spec = bench_spec()
    assert spec == yaml.safe_load(OUR_CASES.read_text())
    labels = [c[0] for c in cases([1, 2], ["fp32", "bf16"])]
    assert labels[:2] == list(spec["cases"]) and labels[-len(spec["bf16"]):] == [f"{c} bf16" for c in spec["bf16"]]
    for name, s in spec["series"].items():
        assert [f"{name} {s['letter']}={n}" for n in (1, 2)] == [label for label in labels if label.startswith(f"{name} ")
                                                                  and not label.endswith("bf16")]


def test_the_cases_come_from_the_spec():
    assert cases([2, 4], ["fp32", "bf16"], OTHER) == [
        ("Plain", ["algo=plain"]), ("Wide W=2", ["algo=wide", "algo.width=2"]), ("Wide W=4", ["algo=wide", "algo.width=4"]),
        ("Plain bf16", ["algo=plain", "precision=bf16"]), ("Wide W=4 bf16", ["algo=wide", "algo.width=4", "precision=bf16"])]
    assert [c[0] for c in cases([2], ["bf16"], OTHER)] == ["Plain bf16", "Wide W=4 bf16"]


def _row(case: str, train: float, infer: float) -> dict:
    return {"case": case, "training_ms": {"median": train, "min": train, "max": train},
            "inference_ms": {"median": infer, "min": infer, "max": infer}}


def test_the_report_takes_its_goals_series_baseline_and_pairs_from_the_results_spec():
    rows = [_row("Plain", 2.0, 0.1), *(_row(f"Wide W={n}", 1.0 + n, 0.1 * n) for n in (1, 2, 4)),
            _row("Plain bf16", 1.0, 0.1), _row("Wide W=4 bf16", 2.5, 0.4)]
    result = {"rows": rows, "spec": OTHER, "sb3_cases": {"SB3 Plain": {"class": "TD3", "net_arch": [8, 8], "batch_size": 4}},
              "env": "Pendulum-v1", "threads": 1, "device": "cpu", "repeats": 1, "iterations": 5, "actions": 5, "cpu": "a cpu",
              "machine": {"cores": 2}, "commit": "abc", "versions": {}, "sb3": None, "wall_time_s": 60.0}
    assert goal_rows(result) == [("Wide W=4 over Plain", 2.5, 2.0, "NOT met"), ("Wide W=4 inference", pytest.approx(0.4), 0.5, "met")]
    assert [line.split(" | ")[:2] for line in scaling_lines(result)[2:]] == [["| Wide", "training"], ["| Wide", "inference"]]
    text = render(result).markdown
    for part in ("| case | training ms/iter | range | x Plain |", "| Wide W=4 | 5.000 |", "(Wide: one pass per width)",
                 "Wide should grow linearly in W.", "| Plain | 2.000 | 1.000 | 2.00x |", "(SB3 Plain: 8-8, batch 4; a note on SB3)"):
        assert part in text, part
    for name in ("Multi-TD3", "DBDDPG", "SB3 TD3"):  # nothing of the shipped spec
        assert name not in text, name


@pytest.mark.parametrize("edit, named", [
    (lambda s: s.pop("goals"), "its top level: allowed is a mapping with exactly the keys"),
    (lambda s: s.update(cases={"Plain": "algo=plain"}), "cases: allowed is a mapping of label -> a list of key=value overrides"),
    (lambda s: s["series"]["Wide"].pop("letter"), "series.Wide: allowed is a mapping with exactly the keys"),
    (lambda s: s["series"]["Wide"].update(key=3), "series.Wide: allowed is overrides a list of key=value"),
    (lambda s: s.update(bf16=["Wide W=0"]), "bf16: 'Wide W=0': allowed is a label of cases, or <series> <letter>=<n>"),
    (lambda s: s.update(bf16=["Narrow"]), "bf16: 'Narrow': allowed is a label of cases"),
    (lambda s: s.update(lines={"Plain": 1}), "lines: allowed is a mapping of label -> a matplotlib line style"),
    (lambda s: s["goals"][1].update(time="wall_ms"), "goals[1]: allowed is {what: text"),
    (lambda s: s["goals"][0].update(bound=True), "goals[0]: allowed is"),
    (lambda s: s.update(baseline=None), "baseline and sb3_note: allowed is strings"),
])
def test_a_malformed_spec_is_refused_in_one_line_naming_the_file_and_the_key(edit, named, tmp_path):
    spec = copy.deepcopy(OTHER)
    edit(spec)
    path = tmp_path / "cases.yaml"
    path.write_text(yaml.safe_dump(spec))
    with pytest.raises(ConfigError) as e:
        bench_spec(path)
    assert str(e.value).startswith(f"{path}: {named}") and "\n" not in str(e.value), str(e.value)
    path.write_text("cases: [\n")
    with pytest.raises(ConfigError, match=rf"^{path}: not readable as yaml"):
        bench_spec(path)
    assert check_spec(copy.deepcopy(OTHER)) == OTHER


def _code_strings(path: Path) -> list[str]:
    """The string constants of a module's code: not its docstrings."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree) if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef))
            and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]


def test_neither_the_bench_nor_its_report_names_an_algorithm_in_its_code():
    import algorithms

    spec = bench_spec()
    names = {*algorithms.REGISTRY, *spec["cases"], *spec["series"], spec["baseline"], "TD3", "DDPG"}
    for path in (ROOT / "harness" / "bench.py", ROOT / "harness" / "report" / "bench.py"):
        named = sorted({n for s in _code_strings(path) for n in names if n in s.replace("stable_baselines3", "")})
        assert named == [], (path.name, named)
