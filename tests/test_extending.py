"""docs/extending.md, done from temporary files: its experiment (a claim over two registry algorithms) on its Box env
with no published reference, reproduced at the smoke budget with no edit to harness/. The blocks are read from the page
itself, so the recipe and the test cannot drift apart."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

import algorithms
from harness import experiment
from harness.__main__ import main

DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", DOC.read_text(), re.S)


def test_the_recipes_blocks_name_registry_algorithms_and_a_known_report_kind():
    from harness.report import KINDS

    exp = yaml.safe_load(blocks("yaml")[0])
    used = {o.split("=", 1)[1] for overrides in exp["variants"].values() for o in overrides if o.startswith("algo=")}
    assert used and used <= set(algorithms.REGISTRY)
    assert exp["report"] in KINDS and {c["a"] for c in exp["claims"]} | {c["b"] for c in exp["claims"]} <= set(exp["variants"])


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_an_experiment_with_a_claim_on_an_env_with_no_reference_runs_at_the_smoke_budget(tmp_path, monkeypatch):
    conf, code = tmp_path / "conf", tmp_path / "code"
    (conf / "experiment").mkdir(parents=True)
    code.mkdir()
    (conf / "experiment" / "reach.yaml").write_text(blocks("yaml")[0])
    (code / "reach_env.py").write_text(blocks("python")[0])
    monkeypatch.setenv(experiment.EXTRA, str(conf))
    monkeypatch.syspath_prepend(str(code))
    monkeypatch.setenv("PYTHONPATH", f"{code}:{__import__('os').environ.get('PYTHONPATH', '')}")  # the trials' own processes
    out = tmp_path / "out"
    assert main(["reproduce", "reach", "--budget", "smoke", "--out", str(out), "--jobs", "2",
                 "algo.hidden=[16,16]", "algo.buffer_size=1000"]) == 0
    text = (out / "reach.md").read_text()
    exp = yaml.safe_load(blocks("yaml")[0])
    env = exp["envs"][0]
    assert text.startswith(f"# {exp['title']}\n")
    assert f"No normalisation reference (`harness/conf/reference/{exp['normalisation']}.yaml`) for {env}" in text
    for variant in exp["variants"]:  # every table has every variant: final return, has learning happened, IQM
        assert f"| {env} | {variant} | 2 / 0 |" in text and f"| {env} | {variant} | 2 |" in text and f"\n| {variant} | " in text
    claim = exp["claims"][0]
    (line,) = [x for x in text.splitlines() if x.startswith(f"- ({claim['id']}) {claim['text']}: ")]
    assert re.match(rf"- \({claim['id']}\) {claim['text']}: (\*\*(supported|contradicted|undecided)\*\*|undecided \()", line), line
    assert (out / "figures" / "reach.png").stat().st_size > 1000 and (out / "reach_scores.csv").exists()
