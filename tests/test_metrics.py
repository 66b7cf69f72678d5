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
    assert m["command_variation"] == pytest.approx(5 * (T - tau), rel=1e-12)
    # tau sum_{k=1}^{N-1} | ||u_k|| - ||u_{k-1}|| |: ||u|| = 5 t rises by 5 tau each step
    assert m["speed_variation"] == pytest.approx(tau * 5 * (T - tau), rel=1e-12)
    assert m["final_error"] == pytest.approx(np.exp(-T))
    assert m["peak_joint_speed"] == 2.0
    assert m["min_sigma"] == 0.3
    assert m["error_after_1_5s"] == pytest.approx(np.exp(-1.5), rel=1e-12)


def test_jump_from_rest_counts_in_command_variation_not_in_speed_variation():
    tr = synthetic()
    tr.u = np.ones_like(tr.u)  # a constant command switched on at t = 0
    assert metrics(tr)["command_variation"] == pytest.approx(np.sqrt(8.0))
    assert metrics(tr)["speed_variation"] == 0.0


def test_speed_variation_is_the_matlab_expression_not_a_vector_acceleration():
    """Table I's Acc.: ``sum(abs(diff(norm_u))) * tau`` over the samples k = 0..N-1, so a
    command that turns at constant speed has none, and the final sample u_N does not count."""
    n, tau = 400, 0.01
    t = np.arange(n + 1) * tau
    tr = synthetic(n, tau)
    tr.u = np.zeros((n + 1, 8))
    tr.u[:, 1], tr.u[:, 2] = 2.0 * np.cos(np.pi * t), 2.0 * np.sin(np.pi * t)  # ||u|| = 2
    tr.u[-1] = 100.0
    m = metrics(tr)
    assert m["speed_variation"] == pytest.approx(0.0, abs=1e-12)
    # the chord of a turn of pi tau rad on a circle of radius 2, N - 1 times, plus the jump to 2
    chord = 2 * 2.0 * np.sin(np.pi * tau / 2)
    assert m["command_variation"] == pytest.approx(2.0 + (n - 1) * chord, rel=1e-12)
    # a speed that oscillates: the total variation of |sin| sampled, times tau
    tr.u[:, 1], tr.u[:, 2] = np.sin(np.pi * t), 0.0
    tr.u[-1] = 100.0
    speed = np.abs(np.sin(np.pi * t[:-1]))
    assert metrics(tr)["speed_variation"] == pytest.approx(
        tau * np.abs(np.diff(speed)).sum(), rel=1e-12
    )
    # the grid hits every peak and zero of |sin(pi t)|: four humps up and down over [0, 3.99]
    # s, the last cut at t = 3.99: a total variation of 8 - sin(0.01 pi)
    assert metrics(tr)["speed_variation"] == pytest.approx(
        tau * (8 - np.sin(np.pi * 0.01)), rel=1e-9
    )


def test_short_runs_have_no_late_error():
    tr = synthetic(n=100)
    assert "error_after_1_5s" not in metrics(tr)
