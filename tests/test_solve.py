"""The IPOPT wrapper's warm re-solves: a failed warm start is detected early (after
`WARM_MAX_ITER` iterations, about a cold solve's count, not 100) and the forward solve falls
back to a cold start whose answer equals an independent cold solve."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import hybrid_casadi as hc
from hybrid_casadi import solve

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper.toml"


def test_failed_warm_start_costs_at_most_the_cap_then_falls_back(monkeypatch):
    calls = []
    original = solve.CompiledNLP.solve

    def recording(self, x0, p, lbx=None, ubx=None, lam_g0=None, lam_x0=None, capped=True, fast=True):
        rep = original(self, x0, p, lbx, ubx, lam_g0, lam_x0, capped, fast)
        calls.append((lam_g0 is not None and capped, rep.iterations, rep.success))
        return rep

    base = hc.load_problem(PAPER, {"tube.tendons.0.tension": 13.734, "magnet.direction": [0, 0, 1]})
    far = hc.with_values(base, {"tube.tendons.0.tension": 0.0, "magnet.direction": [0, 0, -1]})
    cold = hc.forward(far, model="coupled")  # reference: a cold solve
    hc.forward(base, model="coupled")
    monkeypatch.setattr(solve.CompiledNLP, "solve", recording)
    warm = hc.forward(far, model="coupled", warm=True)  # warm from a far-away solution
    warm_calls = [c for c in calls if c[0]]
    assert warm_calls and all(it <= solve.WARM_MAX_ITER for _, it, _ in warm_calls)
    assert any(not ok for _, _, ok in warm_calls), "the warm start was expected to fail here"
    assert warm.solved and cold.solved
    np.testing.assert_allclose(warm.balls, cold.balls, atol=1e-9)
