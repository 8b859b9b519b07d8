"""`python -m harness bench` at a tiny size: every case measured, the report and figure written, bad input refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.__main__ import main
from harness.bench import cases
from harness.report.bench import _fit


@pytest.mark.slow  # > 10 s: trains, kills or sweeps (`pytest -m 'not slow'` is the fast tier)
def test_bench_writes_table_figure_and_scaling(tmp_path, capsys, monkeypatch):
    """The command asks for every case of round 1 (operator profiles and floors) in a fresh process; the first two get
    one here (the spawn, the pickled case and its result back), the other six and round 2 are measured in this process:
    a spawn costs more than the tiny block it times (torch imported again, ~4 s each), and what is checked here is the
    report of whatever was measured, not how quiet the measurement was."""
    from harness import isolate

    spawned, in_process = [], []

    def fresh_in_round_1(fn, *args, threads: int = 1):
        if fn.__name__ == "bench_case" and args[-1] is False:  # floors=False: round 2 on
            in_process.append(args[0]["algo"]["name"])
            return fn(*args)
        spawned.append(fn.__name__)
        return real(fn, *args, threads=threads) if len(spawned) <= 2 else fn(*args)

    real = isolate.in_fresh_process
    monkeypatch.setattr(isolate, "in_fresh_process", fresh_in_round_1)
    out = tmp_path / "out"
    assert main(["bench", "--env", "pendulum", "--iterations", "5", "--actions", "10", "--repeats", "2", "--n", "1,2,3",
                 "--precision", "fp32", "--no-sb3", "--ops", "4", "--out", str(out), "algo.hidden=[32,32]"]) == 0
    assert spawned == ["bench_case"] * 8 and len(in_process) == 8  # every case once in each round, round 1's asked fresh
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
    # Which ops are costliest is a timing, not asserted here: on tiny networks and busy cores add_/copy_ can outrank the GEMMs
    # (seen in a CI run beside two training processes). `nox -s bench` prints them.
    assert f"{labels[0]}, per update" in printed and f"- {labels[0]}, per update: " in text
    for r in result["rows"]:  # round 1 also measured the floors, which lie below what was measured
        f = r["floor"]
        assert 0 < f["training_ms"] < r["training_ms"]["median"] and 0 < f["inference_ms"] < r["inference_ms"]["median"]
        assert f["gemm_gflops"] > 0 and f["read_gbps"] > 0 and f["env_step_ms"] > 0
    td3 = result["rows"][0]
    assert "## How close to this machine's limit" in text
    assert f"| TD3 | {td3['floor']['update_gflop']:.3f} | {td3['floor']['training_ms']:.3f} | {td3['training_ms']['median']:.3f} |" in text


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


def _profiled(agent, updates: int, actions: int):
    from torch.profiler import profile

    with profile(record_shapes=True, with_flops=True) as upd:
        for _ in range(updates):
            agent.update()
    obs = np.zeros(agent.obs_dim, np.float32)
    with profile(record_shapes=True, with_flops=True) as act:
        for _ in range(actions):
            agent.act(obs, explore=False)
    return upd, act


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_work_per_step_counts_td3s_matmuls_from_the_layer_shapes(precision):
    """The floors' inputs against a count written out by hand: every GEMM of a TD3 update (forward, backward and
    the ones autograd must skip), and every weight matrix a greedy action reads. Under bf16 autocast each matmul is
    dispatched twice (autocast, then the kernel): counted once."""
    import algorithms
    from harness.profile import work_per_step

    from .conftest import ACT_DIM, OBS_DIM, fill, make_agent

    S, A, H, B = OBS_DIM, ACT_DIM, 16, 32
    agent = make_agent("td3", hidden=[H, H], batch_size=B, policy_delay=2)
    agent.precision = precision
    assert isinstance(agent, algorithms.TD3)
    fill(agent, 100)
    agent.update()  # update 1: state initialisation, odd (no actor step)
    upd, act = _profiled(agent, 4, 5)  # updates 2..5: critic 4 times, actor at 2 and 4
    layers_c, layers_a = [(S + A, H), (H, H), (H, 1)], [(S, H), (H, H), (H, A)]
    gemm = lambda shapes, members=1: sum(2 * members * B * i * o for i, o in shapes)  # noqa: E731
    critic_step = (gemm(layers_a)  # target actor
                   + gemm(layers_c, 2) * 2  # target critics, critics
                   + gemm(layers_c, 2)  # critics' weight gradients
                   + gemm(layers_c[1:], 2))  # their input gradients, but not the first layer's (the batch needs none)
    actor_step = (gemm(layers_a) + gemm(layers_c)  # actor, then Q1 on its actions
                  + gemm(layers_c)  # Q1's input gradients down to the action; no critic weight gradients
                  + gemm(layers_a) + gemm(layers_a[1:]))  # the actor's weight and input gradients (not the state's)
    w = work_per_step(upd, 4, act, 5)
    assert w["update_gflop"] == pytest.approx((4 * critic_step + 2 * actor_step) / 4 / 1e9, rel=1e-12)
    assert w["action_weight_mb"] == pytest.approx(4 * sum(i * o for i, o in layers_a) / 1e6, rel=1e-12)


def test_work_per_step_counts_every_head_a_multi_td3_action_reads():
    from harness.profile import work_per_step

    from .conftest import ACT_DIM, OBS_DIM, fill, make_agent

    S, A, H, N = OBS_DIM, ACT_DIM, 16, 3
    agent = make_agent("multi_td3", hidden=[H, H], n_heads=N, shared_layers=1, batch_size=8)
    fill(agent, 50)
    agent.update()
    upd, act = _profiled(agent, 1, 7)
    actor = S * H + N * (H * H + H * A)  # one shared layer, then N heads
    q1 = (S + A) * H + H * H + H  # Eq. (4) scores the N actions with Q1 only
    assert work_per_step(upd, 1, act, 7)["action_weight_mb"] == pytest.approx(4 * (actor + q1) / 1e6, rel=1e-12)
