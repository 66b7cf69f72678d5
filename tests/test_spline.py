"""The schedule between its knots (dqlqr.planner.spline, dqlqr.hermite) against fine solves."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dqlqr
from dqlqr.control import LQRController
from dqlqr.errors import InputError, ScheduleError
from dqlqr.hermite import Hermite
from dqlqr.planner.spline import ScheduleSpline


@pytest.fixture(scope="module")
def paper():
    return dqlqr.load_scenario("paper")


@pytest.fixture(scope="module")
def lsoda_pair(paper):
    coarse = paper.with_overrides(step=0.01, solver="lsoda").plan()
    fine = paper.with_overrides(solver="lsoda").plan()
    return coarse, fine


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_hermite_is_fourth_order_on_a_smooth_function():
    # sin with exact slopes: halving the step divides the error by about 16
    errs = []
    for n in (20, 40):
        t = np.linspace(0.0, 2.0, n + 1)
        h = Hermite(0.0, 2.0 / n, np.sin(t)[:, None], np.cos(t)[:, None])
        x = np.linspace(0.0, 2.0, 997)
        errs.append(np.abs(h.at(x)[:, 0] - np.sin(x)).max())
        y, dy = h.one(1.2345)
        assert y[0] == pytest.approx(np.sin(1.2345), abs=errs[-1] * 1.01)
        assert dy[0] == pytest.approx(np.cos(1.2345), abs=1e-4)
    assert 14.0 < errs[0] / errs[1] < 18.0


def test_hermite_refuses_times_outside():
    h = Hermite(1.0, 0.5, np.zeros((3, 1)), np.zeros((3, 1)))
    with pytest.raises(InputError, match=r"covers \[1, 2\] s"):
        h.one(2.5)
    with pytest.raises(InputError):
        h.at([0.5, 1.0])


def test_spline_between_knots_against_a_fine_solve(paper, lsoda_pair):
    coarse, fine = lsoda_pair
    spline = ScheduleSpline(coarse, paper.trajectory, paper.weights)
    P, xi = spline.at(fine.t)
    # measured: 1.03e-4 (P) and 8.8e-5 (xi) of the largest entries; linear interpolation 9.3e-3
    assert _rel(P, fine.P) < 2e-4
    assert _rel(xi, fine.xi) < 2e-4
    lin = np.stack([np.interp(fine.t, coarse.t, coarse.xi[:, i]) for i in range(8)], axis=1)
    assert _rel(lin, fine.xi) > 20 * _rel(xi, fine.xi)
    # at the knots: the knots, to rounding
    Pk, xik = spline.at(coarse.t)
    assert _rel(Pk, coarse.P) < 1e-14 and _rel(xik, coarse.xi) < 1e-14


def test_law_at_one_is_law_at(paper, lsoda_pair):
    coarse, _ = lsoda_pair
    spline = ScheduleSpline(coarse, paper.trajectory, paper.weights)
    t = np.array([0.0, 0.0137, 1.5, 2.99951, 3.0])
    G, f = spline.law_at(t)
    P, _ = spline.at(t)
    for i, ti in enumerate(t):
        g1, f1 = spline.law_at_one(float(ti))
        np.testing.assert_allclose(g1, G[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(f1, f[i], rtol=0, atol=1e-12)
        # the law is interpolated as R^-1 P (R^-1 times the knots): R^-1 times the spline of P,
        # to rounding relative to the gains' largest entry
        rP = P[i] / paper.weights.r.values[0][0, 0]
        np.testing.assert_allclose(G[i], rP, rtol=1e-12, atol=1e-14 * np.abs(G).max())
    with pytest.raises(InputError, match=r"covers \[0, 3\] s"):
        spline.law_at_one(3.1)


def test_ten_ms_schedule_played_at_one_ms(paper):
    base = paper.simulate().meta["metrics"]
    coarse = paper.with_overrides(step=0.01, solver="rk4").plan()
    ctrl = paper.controller(coarse)
    run = paper.simulate(ctrl).meta["metrics"]
    # measured: -0.14% in Err., +0.02% in Vel. (the paper's euler at 10 ms: +1.3%, its own
    # first-order error at that step, not the interpolation's)
    assert abs(run["error"] / base["error"] - 1) < 0.01
    assert abs(run["velocity"] / base["velocity"] - 1) < 0.01
    assert ctrl.describe()["schedule_step"] == pytest.approx(0.01)


def test_the_grid_path_is_unchanged(paper):
    schedule = paper.plan()
    with_spline = paper.simulate(paper.controller(schedule))
    plain = paper.simulate(LQRController(schedule, pinv=paper.pseudoinverse()))
    np.testing.assert_array_equal(with_spline.u, plain.u)
    np.testing.assert_array_equal(with_spline.q, plain.q)
    with pytest.raises(ScheduleError, match="does not match"):
        paper.simulate(LQRController(paper.with_overrides(step=0.01).plan()))


def test_cli_simulate_plays_a_schedule_of_another_step(tmp_path, paper):
    from cli_runner import run_cli

    plan = tmp_path / "s10.npz"
    paper.with_overrides(step=0.01, solver="rk4").plan().save(plan)
    code, out, err = run_cli(["simulate", "paper", "--schedule", str(plan), "--json"], tmp_path)
    assert code == 0, err
    got = json.loads(out)
    base = paper.simulate().meta["metrics"]
    assert abs(got["metrics"]["error"] / base["error"] - 1) < 0.01
    assert got["steps"] == 3000


def test_command_at_a_knot_is_the_grid_command(paper):
    ctrl = paper.controller()
    q = paper.q0
    h, J = paper.robot.pose_and_jacobian(q)
    k = 1234
    h_d, dh_d = paper.trajectory.sample(k * paper.step)
    on_grid = ctrl.command(k, h, J, h_d, dh_d)
    at_time = ctrl.command_at(k * paper.step, h, J, h_d, dh_d)
    np.testing.assert_allclose(at_time.u, on_grid.u, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(at_time.qdot, on_grid.qdot, rtol=1e-12, atol=1e-15)
    # between knots: between the two neighbours' commands
    mid = ctrl.command_at((k + 0.5) * paper.step, h, J, h_d, dh_d)
    nxt = ctrl.command(k + 1, h, J, h_d, dh_d)
    lo, hi = np.minimum(on_grid.u, nxt.u), np.maximum(on_grid.u, nxt.u)
    assert np.all(mid.u >= lo - 1e-9) and np.all(mid.u <= hi + 1e-9)


_M = np.random.default_rng(7).normal(size=(8, 8))
_R_FULL = (0.001 * (np.eye(8) + 0.1 * _M @ _M.T)).tolist()  # constant, symmetric, not diagonal


@pytest.mark.parametrize("r", [_R_FULL, [[0.0, 0.001], [3.0, 0.004]]], ids=["full", "varying"])
def test_law_at_one_with_other_r(paper, r):
    # G = R^-1(t) P(t), f = R^-1(t) xi(t), against the spline of P, xi and R^-1 at t
    scn = paper.with_overrides(step=0.01, solver="rk4", r=r)
    weights = scn.weights
    spline = ScheduleSpline(scn.plan(), paper.trajectory, weights)
    t = np.array([0.0, 0.0137, 1.5, 2.99951, 3.0])
    P, xi = spline.at(t)
    rinv = np.linalg.inv(weights.r.at(t))
    G, f = spline.law_at(t)
    scale_G, scale_f = np.abs(G).max(), np.abs(f).max()
    np.testing.assert_allclose(G, rinv @ P, rtol=0, atol=1e-13 * scale_G)
    np.testing.assert_allclose(f, (rinv @ xi[..., None])[..., 0], rtol=0, atol=1e-13 * scale_f)
    for i, ti in enumerate(t):
        g1, f1 = spline.law_at_one(float(ti))
        np.testing.assert_allclose(g1, G[i], rtol=0, atol=1e-13 * scale_G)
        np.testing.assert_allclose(f1, f[i], rtol=0, atol=1e-13 * scale_f)
    assert scale_G > 1.0 and scale_f > 0.0  # real gains
