"""docs/extending.md, done from temporary files: its experiment (a claim over two registry algorithms) on its Box env
with no published reference, reproduced at the smoke budget with no edit to harness/. The blocks are read from the page
itself, so the recipe and the test cannot drift apart."""

from __future__ import annotations

import os
import re
import subprocess
import sys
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


def test_the_reference_block_normalises_the_recipes_env_and_a_refusal_names_the_reference_file(tmp_path, monkeypatch, capsys):
    """The page's reference, used by its experiment with `unnormalised: refuse`: the plan finds the env's high (it is
    keyed by the env as the experiment names it); keyed otherwise, the refusal names the reference file where it lies."""
    conf, code = tmp_path / "conf", tmp_path / "code"
    (conf / "experiment").mkdir(parents=True)
    (conf / "reference").mkdir()
    code.mkdir()
    exp = yaml.safe_load(blocks("yaml")[0])
    exp.update(normalisation="my_reference", unnormalised="refuse")
    (conf / "experiment" / "reach.yaml").write_text(yaml.safe_dump(exp))
    (code / "reach_env.py").write_text(blocks("python")[0])
    reference = blocks("yaml")[1]
    assert reference.startswith("# reference/my_reference.yaml")
    monkeypatch.setenv(experiment.EXTRA, str(conf))
    monkeypatch.syspath_prepend(str(code))
    (conf / "reference" / "my_reference.yaml").write_text(reference)
    args = ["reproduce", "reach", "--budget", "smoke", "--out", str(tmp_path / "out"), "--dry-run"]
    assert main(args) == 0, capsys.readouterr().err
    (conf / "reference" / "my_reference.yaml").write_text(reference.replace('"reach_env:ReachBox-v0"', "ReachBox-v0"))
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "has no high in" in err and str(conf / "reference" / "my_reference.yaml") in err and not (tmp_path / "out").exists()


TOY_EXPERIMENT = """\
title: "Toy: TD3 with its actor updated at every step"
report: returns
seeds: 2
envs: [pendulum]
variants:
  TD3 every step: [algo=td3_every_step]
  TD3: [algo=td3]
claims:
  - {id: "1", text: TD3 every step beats TD3, test: rank, metric: score, a: TD3 every step, b: TD3}
"""
TOY_SWEEP = """\
title: Target smoothing tau (TD3 every step)
help: the outside algorithm's tau over a two-point grid.
base: [algo=td3_every_step]
key: algo.tau
grid: [0.005, 0.02]
axis: {label: tau (Polyak step), scale: linear}
"""


@pytest.mark.slow  # > 10 s: trains and sweeps
def test_an_algorithm_registered_from_outside_the_package_trains_reports_and_sweeps(tmp_path):
    """The recipe's module and yaml, from temporary folders only (no edit of algorithms/ or harness/): an experiment with
    the new algorithm beside TD3 trains at the smoke budget in worker processes, its report has the variant and the claim,
    each run trained the new class's config, and a sweep over one of its keys trains every grid point with it."""
    code, conf = tmp_path / "code", tmp_path / "conf"
    for folder in (code, conf / "algo", conf / "experiment"):
        folder.mkdir(parents=True)
    (code / "my_algorithms.py").write_text(blocks("python")[1])
    (conf / "algo" / "td3_every_step.yaml").write_text(blocks("yaml")[3])
    (conf / "experiment" / "toy.yaml").write_text(TOY_EXPERIMENT)
    (tmp_path / "tau.yaml").write_text(TOY_SWEEP)
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": f"{code}:{root}", "HARNESS_EXTRA_CONF": str(conf), "ALGORITHMS_PLUGINS": "my_algorithms"}
    small = ["algo.hidden=[16,16]", "algo.buffer_size=1000"]
    res = subprocess.run([sys.executable, "-m", "harness", "reproduce", "toy", "--budget", "smoke", "--out", "out", "--jobs", "2", *small],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    text = (tmp_path / "out" / "toy.md").read_text()
    for variant in ("TD3 every step", "TD3"):
        assert f"| pendulum | {variant} | 2 / 0 |" in text
    assert re.search(r"- \(1\) TD3 every step beats TD3: (\*\*(supported|contradicted|undecided)\*\*|undecided \()", text)
    for cfg_path in (tmp_path / "out" / "runs" / "toy" / "pendulum" / "td3_every_step").glob("seed*/config.yaml"):
        algo = yaml.safe_load(cfg_path.read_text())["algo"]
        assert algo["name"] == "td3_every_step" and algo["policy_delay"] == 1
    res = subprocess.run([sys.executable, "-m", "sweeps", "tau.yaml", "--budget", "smoke", "--studies", "studies", "--out", "out", *small],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    configs = [yaml.safe_load(p.read_text())["algo"] for p in (tmp_path / "studies").glob("**/config.yaml")]
    assert sorted(c["tau"] for c in configs) == [0.005, 0.02] and {c["name"] for c in configs} == {"td3_every_step"}
    assert "# Sweep: Target smoothing tau (TD3 every step)" in (tmp_path / "out" / "sweep_tau.md").read_text()


def test_the_hyperparameter_recipe_adds_a_checked_key_that_the_memory_check_counts(tmp_path):
    """The page's third block, in a process of its own (registering pollutes the registry): the new key is checked by its
    rule in one line, and the memory check counts its critics."""
    (tmp_path / "ensemble.py").write_text(blocks("python")[2])
    probe = """
import algorithms, ensemble
from algorithms.config import ConfigError
from harness import config as hc
algo = {**hc.to_container(hc.load(["algo=td3"]))["algo"], "name": "ensemble_td3"}
cls = algorithms.get("ensemble_td3")
assert cls.critic_members(algorithms.make_config("ensemble_td3", {**algo, "n_critics": 3})) == 3
small, large = (cls.memory_bytes(algorithms.make_config("ensemble_td3", {**algo, "n_critics": n}), 17, 6) for n in (2, 6))
assert large["networks"] > small["networks"], (small, large)
for bad in ({**algo, "n_critics": 1}, algo):
    try:
        algorithms.make_config("ensemble_td3", bad)
    except ConfigError as e:
        print("refused:", e)
"""
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}:{Path(__file__).resolve().parents[1]}"}
    res = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.splitlines() == ["refused: algo.n_critics=1: allowed is a whole number >= 2",
                                       "refused: algo.n_critics: missing; every value must come from the config file"], res.stdout


def test_a_name_that_is_already_taken_is_refused_for_a_class_and_for_a_yaml(tmp_path, monkeypatch):
    from algorithms.config import ConfigError
    from algorithms.td3 import TD3
    from harness import config as harness_config

    clash = type("AnotherTD3", (TD3,), {"name": "td3"})
    with pytest.raises(ConfigError, match="AnotherTD3 is named 'td3', which TD3 holds"):
        algorithms.register(clash)
    assert algorithms.REGISTRY["td3"] is TD3
    (tmp_path / "algo").mkdir()
    (tmp_path / "algo" / "td3.yaml").write_text("name: td3\n")
    monkeypatch.setenv("HARNESS_EXTRA_CONF", str(tmp_path))
    with pytest.raises(ConfigError, match=r"HARNESS_EXTRA_CONF: .*algo/td3.yaml defines algo 'td3', which .* already defines; rename one"):
        harness_config.group_options("algo")
