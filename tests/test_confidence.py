"""DBDDPG's confidence rules, against the formulas written out."""

from __future__ import annotations

import math

import torch

from tests.conftest import make_agent


def _softmax(xs):
    z = [math.exp(x) for x in xs]
    return [v / sum(z) for v in z]


def test_absolute_rule_is_the_earlier_softmax_of_minus_e_over_t_and_depends_on_scale():
    e = [0.3, 0.1, 2.0, 0.7]
    agent = make_agent("dbddpg", n_heads=4, confidence_rule="absolute", confidence_temperature=0.5)
    agent.td_ema.copy_(torch.tensor(e))
    torch.testing.assert_close(agent.confidence(), torch.tensor(_softmax([-v / 0.5 for v in e])))
    agent.td_ema.copy_(torch.tensor(e) * 100.0)  # the reason it was replaced: a reward scale changes c
    assert not torch.allclose(agent.confidence(), torch.tensor(_softmax([-v / 0.5 for v in e])), atol=1e-3)


def test_relative_rule_is_the_default_in_the_shipped_config():
    assert make_agent("dbddpg").cfg.confidence_rule == "relative"
