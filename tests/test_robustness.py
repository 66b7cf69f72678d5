"""Robustness (issue 7): singularities, stiff weights, far starts, reference signs, any arm.

Each test would fail without the feature it names: the undamped pseudo-inverse, an unchecked
euler step, a reference taken with its given sign, a pose whose sign jumps.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.control import FeedforwardController, Pseudoinverse
from dqlqr.errors import InputError
from dqlqr.lqr import error_dynamics, plan, riccati_rhs
from dqlqr.simulate import simulate
from dqlqr.stiffness import riccati_rate
from dqlqr.trajectory import PaperTrajectory, SampledTrajectory
from dqlqr.weights import Weights

STEP = 0.001


def joint_path_reference(robot, q_of_t, horizon, bump=None):
    """The tool poses along a joint path, sampled every 10 ms, optionally pushed off it.

    ``bump(t)`` (n, 3) is added to the positions: a reference the arm cannot follow exactly.
    """
    ts = np.linspace(0.0, horizon, round(horizon / 0.01) + 1)
    H = np.array([robot.pose(q) for q in q_of_t(ts)])
    p = dq.translation(H)
    if bump is not None:
        p = p + bump(ts)
    return SampledTrajectory(ts, p, H[:, :4])


def kff(threshold=None):
    pinv = None if threshold is None else Pseudoinverse(threshold=threshold)
    return FeedforwardController(10.0, feedforward="desired", pinv=pinv)


def error_norm(trace):
    return np.linalg.norm(trace.e, axis=1)


# ------------------------------------------------------------------------- singularities

T_SING = 2.0


def comau_wrist_path(ts):
    """theta5 from 0.6 to -0.6 rad (through the wrist singularity theta5 = 0 at t = 1 s)."""
    s = np.asarray(ts) / T_SING
    q = np.tile(dqlqr.paper.THETA0, (s.size, 1))
    q[:, 4] = 0.6 - 1.2 * s
    q[:, 3] = 0.3 * np.sin(np.pi * s)
    q[:, 0] = 0.2 * s
    return q


@pytest.fixture(scope="module")
def wrist_runs(comau):
    """K+FF through the COMAU wrist singularity, damped (the default) and undamped.

    The reference is pushed 3 mm off the joint path along world y near t = 1 s, the direction
    the wrist cannot move in at theta5 = 0 (the lost column of the Jacobian is a twist with
    linear y and angular z).
    """
    bump = lambda ts: np.outer(0.003 * np.exp(-(((ts - 1.0) / 0.15) ** 2)), [0.0, 1.0, 0.0])  # noqa: E731
    ref = joint_path_reference(comau, comau_wrist_path, T_SING, bump)
    q0 = comau_wrist_path(np.array([0.0]))[0]
    return {
        name: simulate(comau, q0, ref, kff(threshold), T_SING, STEP)
        for name, threshold in (("damped", None), ("undamped", 0.0))
    }


def test_the_comau_wrist_singularity_is_crossed_with_bounded_joint_speeds(wrist_runs):
    damped = wrist_runs["damped"]
    assert damped.q[:, 4].max() == pytest.approx(0.6) and damped.q[:, 4].min() < -0.55
    assert damped.sigma_min.min() < 1e-4  # the trace records how close it came
    assert abs(damped.t[np.argmin(damped.sigma_min)] - 1.0) < 0.05
    assert np.abs(damped.qdot).max() < 3.0  # rad/s; the wrist's rated speeds are 6.5-9.6
    e = error_norm(damped)
    assert e[damped.t >= 1.5].max() < 1e-4  # tracking recovers after the singularity
    assert e[-1] < 1e-5


def test_the_undamped_pseudoinverse_sends_far_larger_speeds_there(wrist_runs):
    damped, undamped = wrist_runs["damped"], wrist_runs["undamped"]
    assert np.abs(undamped.qdot).max() > 50 * np.abs(damped.qdot).max()


def test_default_damping_leaves_regular_configurations_exact(comau):
    # above the threshold the damped inverse is the exact pseudo-inverse (the paper's numbers)
    rng = np.random.default_rng(3)
    h_d = PaperTrajectory().sample(0.4)[0]
    for _ in range(5):
        q = np.array(dqlqr.paper.THETA0) + rng.uniform(-0.5, 0.5, 6)
        _, J = comau.pose_and_jacobian(q)
        N = dq.hminus(h_d) @ dq.C8 @ J
        b = rng.normal(size=8)
        x, s_min = Pseudoinverse().solve(N, b)
        assert s_min > Pseudoinverse().threshold
        np.testing.assert_allclose(x, np.linalg.pinv(N) @ b, rtol=1e-10, atol=1e-12)


UR5_BENT = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])


def ur5_stretch_path(ts):
    """The elbow from 0.5 to -0.5 rad: the arm stretches out straight at t = 1 s."""
    s = np.asarray(ts) / T_SING
    q = np.tile(UR5_BENT, (s.size, 1))
    q[:, 2] = 0.5 - 1.0 * s
    q[:, 1] = -math.pi / 2 + 0.3 * s
    return q


def test_a_ur5_asked_to_reach_past_its_stretched_out_elbow_stays_bounded():
    ur5 = dqlqr.load_robot("ur5")
    mid = ur5_stretch_path(np.array([1.0]))[0]
    ur5.pose(mid)
    shoulder = ur5.data.oMi[2].translation.copy()
    out = dq.translation(ur5.pose(mid)) - shoulder
    out /= np.linalg.norm(out)
    # 1 cm beyond the reach of the straight arm, near t = 1 s
    bump = lambda ts: np.outer(0.01 * np.exp(-(((ts - 1.0) / 0.15) ** 2)), out)  # noqa: E731
    ref = joint_path_reference(ur5, ur5_stretch_path, T_SING, bump)
    q0 = ur5_stretch_path(np.array([0.0]))[0]
    damped = simulate(ur5, q0, ref, kff(), T_SING, STEP)
    undamped = simulate(ur5, q0, ref, kff(0.0), T_SING, STEP)
    assert damped.sigma_min.min() < 1e-4
    assert np.abs(damped.qdot).max() < 3.0  # the UR5's rated speeds are 3.15-3.2 rad/s
    assert np.abs(undamped.qdot).max() > 100 * np.abs(damped.qdot).max()
    e = error_norm(damped)
    assert e[damped.t >= 1.5].max() < 1e-3 and e[-1] < 1e-5


# ------------------------------------------------------------------------- stiff weights


def tight_reference_solve(trajectory, weights, horizon):
    """P(0), xi(0) at rtol 1e-12 on the full 8x8 P with the exact A(t), c(t).

    Not the planner's set-up: no spline of A, no packed P, no output interpolation, a
    hundred times tighter tolerance. (BDF and Radau agree with it to 1e-10 but take 5-50 times
    longer with their finite-difference Jacobians.)
    """
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        A, c = error_dynamics(*trajectory.sample(t))
        dP, dxi = riccati_rhs(
            y[:64].reshape(8, 8), y[64:], A, c, weights.q.at(t), np.linalg.inv(weights.r.at(t))
        )
        return np.concatenate([dP.ravel(), dxi])

    knots = np.union1d(weights.q.times, weights.r.times)
    breaks = [horizon, *sorted(knots[(knots > 0) & (knots < horizon)], reverse=True), 0.0]
    y = np.concatenate([weights.S.ravel(), np.zeros(8)])
    for t0, t1 in itertools.pairwise(breaks):
        y = solve_ivp(rhs, (t0, t1), y, method="LSODA", rtol=1e-12, atol=1e-16).y[:, -1]
    return y[:64].reshape(8, 8), y[64:]


def test_lsoda_stays_finite_and_accurate_at_r_1e_8():
    weights = Weights.paper(r=1e-8)
    horizon = 1.5  # past the q ramp (0.5 to 1 s): the stiff part
    schedule = plan(PaperTrajectory(), weights, horizon, STEP, solver="lsoda")
    assert np.all(np.isfinite(schedule.P)) and np.all(np.isfinite(schedule.xi))
    P0, xi0 = tight_reference_solve(PaperTrajectory(), weights, horizon)
    assert np.abs(schedule.P[0] - P0).max() <= 1e-6 * np.abs(P0).max()
    assert np.abs(schedule.xi[0] - xi0).max() <= 1e-5 * np.abs(xi0).max()
    # where q = 1 the solution sits at its steady state sqrt(q r) = 1e-4
    np.testing.assert_allclose(np.diag(schedule.P[1200]), 1e-4, rtol=1e-3)


@pytest.mark.parametrize("r", [1e-6, 1e-7, 1e-8])
def test_euler_refuses_a_step_too_large_for_the_weights(r):
    # 2 sqrt(q / r) step = 2.0, 6.3, 20 for q = 1 and step = 1 ms: at or past the bound 2
    with pytest.raises(InputError) as info:
        plan(PaperTrajectory(), Weights.paper(r=r), 3.0, STEP, solver="euler")
    message = str(info.value)
    assert message.startswith("step: 0.001 s is too large for solver 'euler'")
    assert 'solver "lsoda"' in message
    suggested = float(message.split("or a step of ")[1].split(" s")[0])
    rate, _, _ = riccati_rate(Weights.paper(r=r), 3.0)
    assert suggested * rate < 2.0 and round(3.0 / suggested) * suggested == pytest.approx(3.0)


def test_the_suggested_step_plans_a_finite_schedule():
    weights = Weights.paper(r=1e-7)  # suggested: 0.0002 s
    schedule = plan(PaperTrajectory(), weights, 1.2, 0.0002, solver="euler")
    assert np.all(np.isfinite(schedule.P))
    np.testing.assert_allclose(np.diag(schedule.P[-1001]), math.sqrt(1e-7), rtol=0.02)


def test_the_papers_weights_are_far_inside_the_bound():
    for r in dqlqr.paper.R_VALUES:
        rate, where, _ = riccati_rate(Weights.paper(r=r), 3.0)
        assert rate == pytest.approx(2 * math.sqrt(1.0 / r)) and where == 1.0
    assert STEP * riccati_rate(Weights.paper(r=0.001), 3.0)[0] == pytest.approx(0.0632, abs=1e-4)


def test_a_stiff_terminal_weight_is_refused_too():
    # P starts at S = 100 I: it relaxes at 2 S / r = 2e5 1/s, whatever Q is
    weights = Weights(s=100.0, q=0.0, r=0.001)
    with pytest.raises(InputError, match=r"2 lambda_max\(S R\^-1\) at t = 1 s"):
        plan(PaperTrajectory(), weights, 1.0, STEP, solver="euler")
    with pytest.raises(InputError, match="too large for solver 'rk4'"):
        plan(PaperTrajectory(), weights, 1.0, STEP, solver="rk4")
    assert np.all(np.isfinite(plan(PaperTrajectory(), weights, 1.0, STEP, solver="lsoda").P))


def test_the_rate_peaks_at_a_knot_when_r_varies_too():
    # lambda_max(Q R^-1) is a ratio of linear functions between knots: its peak is at a knot
    weights = Weights(q=[[0.0, 1.0], [2.0, 4.0]], r=[[0.0, 1e-3], [1.0, 1e-6], [2.0, 1e-2]])
    rate, where, _ = riccati_rate(weights, 2.0)
    dense = np.linspace(0.0, 2.0, 20001)
    lam = weights.q.at(dense)[:, 0, 0] / weights.r.at(dense)[:, 0, 0]
    assert where == 1.0 and rate == pytest.approx(2 * np.sqrt(lam.max()), rel=1e-12)
