"""scripts/gpu_check.py, issue 33's GPU check, in its CPU mode (`--device cpu --tiny`): the whole check end to end here,
with a planted failing test among the equation tests, so that one run shows both a failing sub-check reported as FAILED
(and the exit status 1) and the other three PASSED; then the verdict rules on their own, each able to fail."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import clean_env

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "gpu_check.py"


def _load():
    spec = importlib.util.spec_from_file_location("gpu_check_under_test", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


gpu_check = _load()


def _section(report: str, key: str) -> str:
    """The text of section (key) of the report, up to the next section."""
    match = re.search(rf"^## \({key}\) .*?(?=^## |\Z)", report, re.M | re.S)
    assert match, f"no section ({key}) in the report"
    return match.group(0)


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    """One CPU-mode run, a failing test planted in (a): (exit status, stdout, report, report's folder)."""
    folder = tmp_path_factory.mktemp("gpu_check")
    test = folder / "test_planted_failure.py"
    test.write_text("def test_planted_failure():\n    assert 1 + 1 == 3, 'planted: the check must report this'\n")
    out = folder / "gpu_check.md"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--device", "cpu", "--tiny", "--out", str(out),
                           "--equation-tests", *gpu_check.TINY_EQUATION_TESTS, str(test)],
                          cwd=ROOT, env=clean_env(), capture_output=True, text=True, timeout=600)
    assert out.exists(), proc.stdout + proc.stderr
    return proc.returncode, proc.stdout, out.read_text(), folder


def _check_tests_sections(report: str) -> None:
    a = _section(report, "a")
    assert "**FAILED**" in a and "3 passed, 1 failed, 0 errors, 0 skipped, of 4 tests." in a
    assert "test_planted_failure" in a and "planted: the check must report this" in a
    assert re.search(r"\d+ agents on cpu", a)  # the tests really built their agents on the check's device
    b = _section(report, "b")
    assert "**PASSED**" in b and "1 passed, 0 failed" in b and re.search(r"max \|ours - SB3\| .* = [0-9.e+-]+", b)


def _check_timings(report: str) -> None:
    c = _section(report, "c")
    assert "**PASSED**" in c
    for case in ("SB3 TD3", "TD3", "Multi-TD3 N=10"):
        assert re.search(rf"^\| {re.escape(case)} \| hidden .* \| \d+\.\d+ \| \d+\.\d+ \| \d+\.\d+ \| \d+\.\d+ \|$", c, re.M), case


def _check_curve(report: str, folder: Path) -> None:
    d = _section(report, "d")
    assert "**PASSED**" in d and "identical byte for byte" in d
    rows = re.findall(r"^\| (\d+) \| (-?\d+\.\d+) \| (-?\d+\.\d+) \| \+0 \|", d, re.M)
    assert [r[0] for r in rows] == ["0", "100", "200"] and all(r[1] == r[2] for r in rows)
    assert (folder / "gpu_check_curve_run.csv").read_text() == (folder / "gpu_check_curve_twin.csv").read_text()


@pytest.mark.slow  # > 10 s: one whole CPU-mode run (pytest, two trainings, the timings)
def test_the_planted_failure_fails_the_check_and_the_rest_passes(planted):
    rc, stdout, report, folder = planted
    assert rc == 1, stdout
    assert "Verdict: **FAILED** (failed: a)." in report
    assert re.search(r"^\| commit \| .+ \|$", report, re.M) and re.search(r"^\| python / torch \| .+ \|$", report, re.M)
    _check_tests_sections(report)
    _check_timings(report)
    _check_curve(report, folder)
    assert "(a) Slow-loop equation tests: FAILED" in stdout and "(d) Learning curve against its CPU twin: PASSED" in stdout


def _case(outcome="passed", module="tests.test_equations"):
    return {"module": module, "name": "test_x", "outcome": outcome, "message": "why"}


def test_tests_pass_only_when_they_ran_on_the_device():
    ok = {"agents on cuda": 3}
    assert gpu_check.tests_verdict([_case()], 0, ok, "cuda")[0] == "PASSED"
    assert gpu_check.tests_verdict([_case(), _case("skipped")], 0, ok, "cuda")[0] == "FAILED"  # a skip is not a pass
    assert gpu_check.tests_verdict([], 5, ok, "cuda")[0] == "FAILED"  # nothing collected
    assert gpu_check.tests_verdict([_case()], 0, {}, "cuda")[0] == "FAILED"  # no agent reached the device
    status, lines = gpu_check.tests_verdict([_case()], 0, {**ok, "agents on cpu": 1}, "cuda:0")
    assert status == "FAILED" and "built off the device" in lines[0]


def _curves(run: str, twin: str, device: str = "cuda") -> dict:
    return {"run": {"rc": 0, "device": device, "csv": run}, "twin": {"rc": 0, "device": "cpu", "csv": twin}}


def test_curve_rules():
    class Ctx:
        device = "cuda"

    head = "step,mean_return,std_return\n"
    twin = head + "0,-1500.0,10.0\n1000,-900.0,50.0\n"
    assert gpu_check.curve_problems(Ctx, _curves(head + "0,-1500.2,10.0\n1000,-300.0,40.0\n", twin)) == []  # later: reported, not judged
    assert "step-0 evaluations differ" in gpu_check.curve_problems(Ctx, _curves(head + "0,-1490.0,10.0\n1000,-900.0,50.0\n", twin))[0]
    assert "steps differ" in gpu_check.curve_problems(Ctx, _curves(head + "0,-1500.0,10.0\n", twin))[0]
    assert "not finite" in gpu_check.curve_problems(Ctx, _curves(head + "0,-1500.0,10.0\n1000,nan,50.0\n", twin))[0]
    failed = {**_curves(twin, twin), "run": {"rc": 1, "device": "cuda", "csv": ""}}
    assert "exited 1" in gpu_check.curve_problems(Ctx, failed)[0]
    Ctx.device = "cpu"  # the CPU mode: the twin is on the same device, any difference fails
    assert gpu_check.curve_problems(Ctx, _curves(twin, twin, "cpu")) == []
    assert "must be identical" in gpu_check.curve_problems(Ctx, _curves(head + "0,-1500.0,10.0\n1000,-900.5,50.0\n", twin, "cpu"))[0]


def test_exit_status_and_verdict():
    passed, failed, not_run = ({"key": k, "status": s} for k, s in (("a", "PASSED"), ("b", "FAILED"), ("c", "NOT RUN")))
    assert gpu_check.exit_status([passed, not_run]) == 0
    assert gpu_check.exit_status([passed, failed]) == 1
    assert gpu_check.exit_status([not_run]) == 1  # nothing ran: no pass
    assert gpu_check.verdict_text([passed, failed, not_run]) == "**FAILED** (failed: b); not run: c"


def test_no_gpu_here_is_one_line_and_status_2(tmp_path, capsys):
    if __import__("torch").cuda.is_available():
        pytest.skip("a GPU is here")
    assert gpu_check.main(["--device", "cuda", "--out", str(tmp_path / "never.md")]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "no CUDA device" in err and not (tmp_path / "never.md").exists()


def test_only_what_test_code_makes_is_placed_on_the_device():
    """The plugin's torch mode, with the meta device standing in for a GPU: a tensor or a net that test code makes goes
    to the device (through torch's own code too), a generator's device wins over it, and the project's code is left
    as it is (the replay buffer draws its indices on the host)."""
    import numpy as np
    import torch

    from algorithms.buffer import ReplayBuffer

    buffer = ReplayBuffer(8, 2, 1, 1, "cpu")
    for _ in range(8):
        buffer.add(np.zeros(2), np.zeros(1), 0.0, np.zeros(2), False, np.ones(1))
    gpu_check._PLUGIN.update(counts={}, module="here")
    with gpu_check._tests_on_device_mode(torch.device("meta")):
        made, layer = torch.zeros(3), torch.nn.Linear(2, 2)
        seeded = torch.randn(3, generator=torch.Generator())
        batch = buffer.sample(4, torch.Generator())
    assert (made.device.type, layer.weight.device.type, seeded.device.type, batch.obs.device.type) == ("meta", "meta", "cpu", "cpu")
    assert torch.zeros(1).device.type == "cpu"  # and nothing once the mode is left
    assert gpu_check._PLUGIN["counts"]["here"]["test tensors made on the device"] >= 2
