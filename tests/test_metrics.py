"""Table I's integral norms on traces whose integrals are known in closed form."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from dqlqr.metrics import metrics


def synthetic(n=2000, step=0.001):
    t = np.arange(n + 1) * step
    e = np.zeros((n + 1, 8))
    e[:, 0] = np.exp(-t)  # ||e|| = exp(-t)
    u = np.zeros((n + 1, 8))
    u[:, 5] = 3.0 * t  # ||u|| = 3 t, du/dt = 3
    u[:, 6] = -4.0 * t  # now ||u|| = 5 t, ||du/dt|| = 5
    qdot = np.tile(np.linspace(-2.0, 1.0, 6), (n + 1, 1))
    return SimpleNamespace(t=t, e=e, u=u, qdot=qdot, sigma_min=np.full(n + 1, 0.3))


def test_integrals_match_closed_forms():
    tr = synthetic()
    T, tau = 2.0, 0.001
    m = metrics(tr)
    # left Riemann sums over [0, T): error -> 1 - exp(-T), velocity -> 5 T^2 / 2, O(tau) off
    assert m["error"] == pytest.approx(1 - np.exp(-T), abs=tau)
    assert m["velocity"] == pytest.approx(2.5 * T**2, abs=5 * T * tau)
    # ||u_k - u_{k-1}|| with u_{-1} = 0: the ramp starts at 0, so only the slope counts,
    # over the N - 1 steps from u_0 to u_{N-1}: 5 (T - tau)
    assert m["acceleration"] == pytest.approx(5 * (T - tau), rel=1e-12)
    assert m["final_error"] == pytest.approx(np.exp(-T))
    assert m["peak_joint_speed"] == 2.0
    assert m["min_sigma"] == 0.3
    assert m["error_after_1_5s"] == pytest.approx(np.exp(-1.5), rel=1e-12)


def test_jump_from_rest_counts_in_acceleration():
    tr = synthetic()
    tr.u = np.ones_like(tr.u)  # a constant command switched on at t = 0
    assert metrics(tr)["acceleration"] == pytest.approx(np.sqrt(8.0))


def test_short_runs_have_no_late_error():
    tr = synthetic(n=100)
    assert "error_after_1_5s" not in metrics(tr)
