"""Controllers: the control laws, the pseudo-inverse, and exact tracking from on the trajectory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dqlqr import dualquat as dq
from dqlqr.control import (
    BatchPseudoinverse,
    FeedforwardController,
    LQRController,
    ProportionalController,
    Pseudoinverse,
)
from dqlqr.errors import InputError, ScheduleError
from dqlqr.loop import simulate
from dqlqr.paper import THETA0
from dqlqr.planner import plan
from dqlqr.trajectory import FunctionTrajectory, PaperTrajectory
from dqlqr.weights import Weights


def joint_line_trajectory(robot, q0, w):
    """h_d(t) = FK(q0 + w t): a reference the arm can follow exactly, with exact derivative."""
    q0, w = np.asarray(q0, float), np.asarray(w, float)

    def h(t):
        return np.stack([robot.pose(q0 + w * ti) for ti in np.atleast_1d(t)]).reshape(
            np.shape(t) + (8,)
        )

    def dh(t):
        return np.stack([robot.pose_jacobian(q0 + w * ti) @ w for ti in np.atleast_1d(t)]).reshape(
            np.shape(t) + (8,)
        )

    return FunctionTrajectory(h, dh, name="joint_line")


@pytest.mark.parametrize("feedforward", ["current", "desired"])
def test_kff_from_on_the_trajectory_stays_at_numerical_zero(comau, feedforward):
    """On the trajectory, K+FF commands the true joint velocity; with a constant joint velocity
    forward Euler is exact, so the error stays at rounding level (not merely small)."""
    w = np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5])
    traj = joint_line_trajectory(comau, THETA0, w)
    trace = simulate(comau, THETA0, traj, FeedforwardController(10.0, feedforward), 0.5, 0.001)
    assert np.abs(trace.e).max() < 1e-10
    assert np.abs(trace.qdot[:-1] - w).max() < 1e-8


def test_k_controller_lags_on_the_same_motion(comau):
    w = np.array([0.3, -0.2, 0.25, 0.4, -0.3, 0.5])
    traj = joint_line_trajectory(comau, THETA0, w)
    trace = simulate(comau, THETA0, traj, ProportionalController(10.0), 0.5, 0.001)
    # without feed-forward the error settles near |dh_d| / k, far from zero
    assert np.linalg.norm(trace.e[-1]) > 1e-3


def test_control_laws_match_the_formulas(comau):
    rng = np.random.default_rng(3)
    q = comau.random_configuration(rng)
    h, J = comau.pose_and_jacobian(q)
    h_d, dh_d = PaperTrajectory().sample(0.7)
    e = dq.error(h, h_d)
    N = dq.hminus(h_d) @ dq.C8 @ J
    Np = np.linalg.pinv(N)

    k = ProportionalController(10.0).command(0, h, J, h_d, dh_d)
    np.testing.assert_allclose(k.u, -10.0 * e, atol=1e-15)
    np.testing.assert_allclose(k.qdot, Np @ (10.0 * e), atol=1e-9)
    np.testing.assert_allclose(k.e, e, atol=1e-15)

    ff = FeedforwardController(10.0).command(0, h, J, h_d, dh_d)
    np.testing.assert_allclose(ff.qdot, Np @ (10.0 * e - dq.mul(dq.conj(h), dh_d)), atol=1e-9)
    ffd = FeedforwardController(10.0, "desired").command(0, h, J, h_d, dh_d)
    np.testing.assert_allclose(ffd.qdot, Np @ (10.0 * e - dq.mul(dq.conj(h_d), dh_d)), atol=1e-9)
    assert k.sigma_min == pytest.approx(np.linalg.svd(N, compute_uv=False)[-1])


def test_lqr_law_is_eq_14(comau):
    traj = PaperTrajectory()
    schedule = plan(traj, Weights.paper(r=0.05), horizon=0.2, step=0.001)
    rng = np.random.default_rng(5)
    q = comau.random_configuration(rng)
    h, J = comau.pose_and_jacobian(q)
    h_d, dh_d = traj.sample(0.1)
    cmd = LQRController(schedule).command(100, h, J, h_d, dh_d)
    e = dq.error(h, h_d)
    P, xi = schedule.P[100], schedule.xi[100]
    np.testing.assert_allclose(cmd.u, -(P @ e + xi) / 0.05, rtol=1e-12, atol=1e-14)
    N = dq.hminus(h_d) @ dq.C8 @ J
    np.testing.assert_allclose(cmd.qdot, np.linalg.pinv(N) @ ((P @ e + xi) / 0.05), atol=1e-9)


def test_pseudoinverse_is_exact_away_from_singularity_and_bounded_at_it():
    rng = np.random.default_rng(0)
    N = rng.normal(size=(8, 6))
    b = rng.normal(size=8)
    x, smin = Pseudoinverse().solve(N, b)
    np.testing.assert_allclose(x, np.linalg.pinv(N) @ b, rtol=1e-10)
    # make N singular: the undamped inverse blows up, the damped one stays bounded
    U, s, Vt = np.linalg.svd(N, full_matrices=False)
    s[-1] = 1e-9
    Ns = U @ np.diag(s) @ Vt
    x_damped, smin = Pseudoinverse(threshold=1e-2, damping=1e-2).solve(Ns, b)
    assert smin == pytest.approx(1e-9)
    assert np.linalg.norm(x_damped) < 1e3 * np.linalg.norm(b)
    x_plain, _ = Pseudoinverse(threshold=0.0).solve(Ns, b)
    assert np.linalg.norm(x_plain) > 1e6
    # continuity across the threshold: no jump where damping switches on
    s_hi, s_lo = s.copy(), s.copy()
    s_hi[-1], s_lo[-1] = 1e-2 * (1 + 1e-9), 1e-2 * (1 - 1e-9)
    xa, _ = Pseudoinverse().solve(U @ np.diag(s_hi) @ Vt, b)
    xb, _ = Pseudoinverse().solve(U @ np.diag(s_lo) @ Vt, b)
    np.testing.assert_allclose(xa, xb, rtol=1e-6)


def test_bad_controller_parameters():
    with pytest.raises(InputError, match="k: expected a finite gain > 0"):
        ProportionalController(-1.0)
    with pytest.raises(InputError, match="k: expected"):
        ProportionalController(float("nan"))
    with pytest.raises(InputError, match="feedforward"):
        FeedforwardController(10.0, "sideways")
    with pytest.raises(InputError, match="threshold"):
        Pseudoinverse(threshold=float("inf"))


def test_schedule_grid_must_match_the_simulation(comau):
    schedule = plan(PaperTrajectory(), Weights.paper(), horizon=0.2, step=0.001)
    with pytest.raises(ScheduleError, match="does not match the simulation"):
        simulate(comau, THETA0, PaperTrajectory(), LQRController(schedule), 0.3, 0.001)
    with pytest.raises(ScheduleError, match="does not match"):
        simulate(comau, THETA0, PaperTrajectory(), LQRController(schedule), 0.2, 0.002)


def test_kff_desired_variant_is_smaller_than_the_papers(paper_traces_1ms, comau):
    """Reading notes: at 1 ms, with h_d* in the feed-forward the error is about 5% below h*'s."""
    from dqlqr import paper

    current = next(tr for c, tr in paper_traces_1ms.items() if c.controller == "kff")
    desired = simulate(
        comau,
        THETA0,
        PaperTrajectory(),
        FeedforwardController(10.0, "desired"),
        paper.HORIZON,
        paper.STEP_1MS,
    )
    ratio = desired.meta["metrics"]["error"] / current.meta["metrics"]["error"]
    assert 0.9 < ratio < 0.97


def test_normal_equations_agree_with_the_svd_where_they_are_used():
    """Far from singular ``solve`` takes Cholesky on ``N^T N`` (#6): the SVD's answer to 1e-12."""
    rng = np.random.default_rng(3)
    pinv = Pseudoinverse()
    for cond in (1.0, 10.0, 99.0, 1e3, 1e6):
        U, _ = np.linalg.qr(rng.normal(size=(8, 6)))
        V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        s = np.geomspace(1.0, 1.0 / cond, 6)
        N = U @ np.diag(s) @ V.T
        b = rng.normal(size=8)
        x, smin = pinv.solve(N, b)
        x_svd, smin_svd = pinv.solve_svd(N, b)
        np.testing.assert_allclose(x, x_svd, rtol=1e-12, atol=1e-12 * np.abs(x_svd).max())
        assert smin == pytest.approx(smin_svd, rel=1e-12)


def _systems(rng, steps: int, crossing: bool, dip: float):
    """Slowly turning systems ``N_k = U_k diag(s_k) V_k^T`` (8 x 6), as along a closed loop: the
    two smallest singular values cross when ``crossing``; ``s_min`` dips to ``dip`` mid-way."""
    from scipy.linalg import expm

    U0, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    V0, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    A, B = rng.normal(size=(8, 8)), rng.normal(size=(6, 6))
    for k in range(steps):
        t = k / (steps - 1)
        U = expm(0.3 * t * (A - A.T)) @ U0
        V = expm(0.3 * t * (B - B.T)) @ V0
        s = np.array([1.0, 0.8, 0.6, 0.45, 0.3, 0.2])
        if crossing:  # the 5th and 6th trade places mid-way
            s[4], s[5] = 0.25 + 0.1 * np.cos(np.pi * t), 0.25 - 0.1 * np.cos(np.pi * t)
        s[np.argmin(s)] = min(s.min(), dip + (s.min() - dip) * abs(2 * t - 1))
        yield U[:, :6] @ np.diag(s) @ V.T, rng.normal(size=8)


def test_batched_pseudoinverse_certifies_s_min_step_after_step():
    """The batch's ``s_min`` (shifted inverse iteration from the last steps, certified by a
    Cholesky factor: no eigenvalue solver per step) within its certified 5e-11 of the SVD's at
    every step, through an eigenvalue crossing and a dip below the damping threshold (the SVD
    path); ``x`` the SVD's; and each system's answers the same bits alone as in the batch."""
    rng = np.random.default_rng(5)
    steps = 400
    cases = [(False, 0.15), (True, 0.15), (False, 0.004)]
    seqs = [list(_systems(rng, steps, c, d)) for c, d in cases]
    batch = BatchPseudoinverse([Pseudoinverse()] * 3)
    alone = [BatchPseudoinverse([Pseudoinverse()]) for _ in cases]
    exact = Pseudoinverse()
    for k in range(steps):
        N = np.array([seq[k][0] for seq in seqs])
        b = np.array([seq[k][1] for seq in seqs])
        x, s_min = batch.solve(N, b)
        for i in range(3):
            x_svd, s_svd = exact.solve_svd(N[i], b[i])
            assert s_min[i] == pytest.approx(s_svd, rel=5e-11), (k, i)
            np.testing.assert_allclose(x[i], x_svd, rtol=0, atol=1e-11 * np.abs(x_svd).max())
            x1, s1 = alone[i].solve(N[i : i + 1], b[i : i + 1])
            np.testing.assert_array_equal(x1[0], x[i])
            assert s1[0] == s_min[i]


def test_pseudoinverse_of_a_non_finite_system_is_nan_not_an_error():
    """A diverged run's ``N`` (NaN or infinity) gives NaN, which the loop marks as diverged;
    the SVD would raise ``LinAlgError``."""
    for bad in (np.nan, np.inf):
        N = np.ones((8, 6))
        N[3, 2] = bad
        x, s_min = Pseudoinverse().solve(N, np.ones(8))
        assert x.shape == (6,) and np.isnan(x).all() and math.isnan(s_min)
    # a finite system near nothing of the sort still solves
    rng = np.random.default_rng(3)
    N = rng.standard_normal((8, 6))
    b = rng.standard_normal(8)
    x, s_min = Pseudoinverse().solve(N, b)
    np.testing.assert_allclose(x, np.linalg.lstsq(N, b, rcond=None)[0], rtol=1e-12, atol=1e-14)
    assert s_min == pytest.approx(np.linalg.svd(N, compute_uv=False)[-1], rel=1e-12)


@pytest.mark.parametrize("s_min", [0.0, 1e-7, 0.003, 0.0099])
def test_damped_pseudoinverse_is_s_over_s2_plus_lambda2(s_min):
    """Below the threshold, ``N^+ = V diag(s_i / (s_i^2 + lambda^2)) U^T`` with
    ``lambda^2 = (1 - (s_min / threshold)^2) damping^2``, written out here on an ``N`` of known
    singular values: one system, a batch, and the SVD path all give it. (``damping`` where
    ``damping^2`` belongs damps ``1 / damping`` = 30 times too much here.)"""
    rng = np.random.default_rng(4)
    U, _ = np.linalg.qr(rng.normal(size=(8, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    s = np.array([2.0, 1.1, 0.6, 0.2, 0.05, s_min])
    N = U @ np.diag(s) @ V.T
    b = rng.normal(size=8)
    threshold, damping = 0.01, 1.0 / 30.0
    lam2 = (1.0 - (s_min / threshold) ** 2) * damping**2
    want = V @ ((s / (s**2 + lam2)) * (U.T @ b))
    pinv = Pseudoinverse(threshold=threshold, damping=damping)
    for x, got_min in (
        pinv.solve(N, b),
        pinv.solve_svd(N, b),
        tuple(
            a[0] for a in BatchPseudoinverse([pinv, pinv]).solve(np.stack([N, N]), np.stack([b, b]))
        ),
    ):
        np.testing.assert_allclose(x, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
        assert got_min == pytest.approx(s_min, abs=1e-12)
    # above the threshold: the exact pseudo-inverse, no damping
    s[-1] = 0.02
    N = U @ np.diag(s) @ V.T
    x, _ = pinv.solve(N, b)
    np.testing.assert_allclose(x, V @ ((1.0 / s) * (U.T @ b)), rtol=1e-10)


def test_lqr_controller_takes_a_schedule_only(comau):
    """A schedule is a :class:`dqlqr.planner.Schedule`: anything else (a function, the arrays
    of one, a path) is refused when the controller is made, naming what came."""
    with pytest.raises(
        InputError, match=r"^schedule: expected a dqlqr\.planner\.Schedule .*got function"
    ):
        LQRController(test_lqr_controller_takes_a_schedule_only)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^schedule: expected .*got str"):
        LQRController("schedule.npz")  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^pinv: expected a dqlqr\.control\.Pseudoinverse"):
        LQRController(plan(PaperTrajectory(), Weights.paper(), 0.01, 0.001), pinv=0.01)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"^pinv: expected"):
        ProportionalController(10.0, pinv="svd")  # type: ignore[arg-type]
