"""`python -m harness bench` at a tiny size: every case measured, the report and figure written, bad input refused."""

from __future__ import annotations

import json

from harness.__main__ import main
from harness.bench import cases
from harness.report.bench import _fit


def test_bench_writes_table_figure_and_scaling(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["bench", "--env", "pendulum", "--iterations", "5", "--actions", "10", "--repeats", "2", "--n", "1,2,3",
                 "--precision", "fp32", "--no-sb3", "--ops", "4", "--out", str(out), "algo.hidden=[32,32]"]) == 0
    result = json.loads((out / "bench.json").read_text())
    labels = [r["case"] for r in result["rows"]]
    assert labels == [c[0] for c in cases([1, 2, 3], ["fp32"])]
    assert labels == ["TD3", "DDPG", "Multi-TD3 N=1", "Multi-TD3 N=2", "Multi-TD3 N=3", "DBDDPG K=1", "DBDDPG K=2", "DBDDPG K=3"]
    for r in result["rows"]:
        for key in ("training_ms", "inference_ms"):
            t = r[key]
            assert 0 < t["min"] <= t["median"] <= t["max"] and len(t["blocks"]) == 2  # one block per round
    text = (out / "bench.md").read_text()
    for r in result["rows"]:
        assert f"| {r['case']} | {r['training_ms']['median']:.3f} |" in text
    assert "not measured in this run" in text  # no SB3 here: its ratios are not claimed
    assert "| Multi-TD3 | training |" in text and "| DBDDPG | inference |" in text
    assert (out / "figures" / "bench_scaling.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "goal" in printed
    for r in result["rows"]:  # --ops: the profile of an update and of an action, costliest first
        for what in ("update", "action"):
            ops = r["ops"][what]
            assert 1 <= len(ops) <= 4 and all(o["op"].startswith("aten::") for o in ops)
            assert [o["us"] for o in ops] == sorted((o["us"] for o in ops), reverse=True) and 0 < sum(o["share"] for o in ops) <= 1 + 1e-9
        assert {"aten::bmm", "aten::baddbmm", "aten::addmm", "aten::mm"} & {o["op"] for o in r["ops"]["update"]}  # the GEMMs show
    assert f"{labels[0]}, per update" in printed and f"- {labels[0]}, per update: " in text


def test_fit_recovers_linear_and_quadratic_costs():
    ns = [1, 2, 5, 10, 20]
    (b, a), r2 = _fit(ns, [0.5 + 0.2 * n for n in ns], 1)
    assert abs(a - 0.5) < 1e-9 and abs(b - 0.2) < 1e-9 and r2 > 0.999999
    (c2, c1, c0), r2q = _fit(ns, [0.1 + 0.01 * n * n for n in ns], 2)
    assert abs(c2 - 0.01) < 1e-9 and r2q > 0.999999


def test_bench_bad_input_exit_2(tmp_path, capsys):
    assert main(["bench", "--n", "0,2", "--out", str(tmp_path)]) == 2
    assert main(["bench", "--precision", "fp16", "--out", str(tmp_path)]) == 2
    assert main(["bench", "--iterations", "0", "--out", str(tmp_path)]) == 2
    assert main(["bench", "--ops", "-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("error: --") for line in err)
    assert not (tmp_path / "bench.md").exists()


def test_scaling_reading_tells_linear_from_quadratic():
    from harness.report.bench import scaling_lines

    ns = [1, 2, 5, 10, 20]
    rows = [{"case": f"Multi-TD3 N={n}", "training_ms": {"median": 4.0 + 2.4 * n}, "inference_ms": {"median": 0.06 + 0.02 * n}} for n in ns]
    rows += [{"case": f"DBDDPG K={n}", "training_ms": {"median": 3.0 + 3.9 * n}, "inference_ms": {"median": 0.2 + 0.01 * n * n}} for n in ns]
    lines = {line.split(" | ")[0] + " | " + line.split(" | ")[1]: line for line in scaling_lines({"rows": rows})[2:]}
    assert lines["| Multi-TD3 | training"].endswith("| linear |")
    assert lines["| DBDDPG | inference"].endswith("| superlinear |")  # 0.01 K^2 is 95% of the cost at K = 20
