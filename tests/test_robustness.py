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
from dqlqr.control import (
    FeedforwardController,
    LQRController,
    ProportionalController,
    Pseudoinverse,
)
from dqlqr.errors import InputError, RunError
from dqlqr.loop import simulate
from dqlqr.planner import error_dynamics, plan, riccati_rhs
from dqlqr.planner.stiffness import riccati_rate
from dqlqr.posture import NullspacePosture
from dqlqr.trajectory import (
    ConstantTrajectory,
    FunctionTrajectory,
    PaperTrajectory,
    SampledTrajectory,
)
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


# ----------------------------------------------------------------- far starts and signs

THETA0 = np.array(dqlqr.paper.THETA0)


def negated(trajectory):
    """The same poses with the other quaternion sign: h_d -> -h_d."""
    return FunctionTrajectory(
        lambda t: -trajectory.sample(t)[0], lambda t: -trajectory.sample(t)[1], name="negated"
    )


@pytest.fixture(scope="module")
def paper_lqr_schedule():
    return plan(PaperTrajectory(), Weights.paper(r=0.001), 3.0, STEP)


@pytest.fixture(scope="module")
def paper_start_runs(comau, paper_lqr_schedule):
    controllers = {"lqr": LQRController(paper_lqr_schedule), "k": ProportionalController(10.0)}
    return {
        kind: simulate(comau, THETA0, PaperTrajectory(), c, 3.0, STEP)
        for kind, c in controllers.items()
    }


# joint offsets from theta0: starts 1 to 1.4 m from t_d(0), 87 to 180 degrees from r_d(0)
FAR_STARTS = {
    "1.0 m, 180 deg": [-1.2, 0.3, 0.0, 0.5, 0.0, 0.0],
    "1.1 m, 155 deg": [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    "1.4 m, 145 deg": [1.3, 0.3, 0.4, 0.0, 0.0, 0.0],
}


@pytest.mark.parametrize("kind", ["lqr", "k"])
@pytest.mark.parametrize("start", list(FAR_STARTS))
def test_far_starts_converge_onto_the_papers_motion(
    comau, paper_lqr_schedule, paper_start_runs, kind, start
):
    q0 = THETA0 + FAR_STARTS[start]
    h0, hd0 = comau.pose(q0), PaperTrajectory().sample(0.0)[0]
    distance = np.linalg.norm(dq.translation(h0) - dq.translation(hd0))
    angle = np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(h0[:4], hd0[:4]))))))
    assert distance >= 0.99 and angle >= 140
    c = LQRController(paper_lqr_schedule) if kind == "lqr" else ProportionalController(10.0)
    trace = simulate(comau, q0, PaperTrajectory(), c, 3.0, STEP)
    late = trace.t >= 2.0
    e, e_paper = error_norm(trace), error_norm(paper_start_runs[kind])
    assert e[0] > 1.0
    np.testing.assert_allclose(e[late], e_paper[late], atol=1e-6)
    # the pose sign never jumps: consecutive poses 1 ms apart are nearly equal, never opposite
    assert np.sum(trace.h[1:] * trace.h[:-1], axis=1).min() > 0.99


def test_the_paper_start_is_a_tie_that_keeps_the_papers_sign(comau, paper_start_runs):
    # h(theta0) . h_d(0) = 0: exactly 180 degrees; the reference moves onto h(theta0)'s side
    h0, (hd0, dhd0) = comau.pose(THETA0), PaperTrajectory().sample(0.0)
    assert abs(np.dot(h0[:4], hd0[:4])) < 1e-15 and np.dot(h0[:4], dhd0[:4]) > 1.0
    assert paper_start_runs["lqr"].meta["reference_sign"] == 1.0
    flipped = simulate(
        comau, THETA0, negated(PaperTrajectory()), ProportionalController(), 3.0, STEP
    )
    assert flipped.meta["reference_sign"] == -1.0
    for name in ("q", "qdot", "h", "h_d", "e", "u"):
        np.testing.assert_array_equal(getattr(flipped, name), getattr(paper_start_runs["k"], name))


@pytest.mark.parametrize("offset", [[0, 0, 0, 0, 0, 0.3], [0.8, -0.4, 0.3, 1.0, 0.5, -1.0]])
def test_a_reference_and_its_negation_give_the_same_motion(comau, paper_lqr_schedule, offset):
    q0 = THETA0 + offset
    runs = [
        simulate(comau, q0, ref, LQRController(paper_lqr_schedule), 3.0, STEP, **opts)
        for ref in (PaperTrajectory(), negated(PaperTrajectory()))
        for opts in ({}, {"align_reference": False})
    ]
    aligned, literal, aligned_neg, literal_neg = runs
    for name in ("q", "qdot", "h", "e", "u"):
        np.testing.assert_array_equal(getattr(aligned, name), getattr(aligned_neg, name))
    assert aligned.meta["reference_sign"] == -aligned_neg.meta["reference_sign"]
    # taken literally, one of the two signs turns the long way round: another motion
    far, near = (
        (literal, literal_neg) if aligned.meta["reference_sign"] < 0 else (literal_neg, literal)
    )
    np.testing.assert_array_equal(near.q, aligned.q)
    assert abs(far.meta["metrics"]["error"] - aligned.meta["metrics"]["error"]) > 0.2
    assert np.abs(far.q[-1] - aligned.q[-1]).max() > 6.0  # a joint one turn further


# ---------------------------------------------------------------------------- any arm

HOMES = {
    "comau_smart_six": tuple(THETA0),
    "ur3": (0.0, -1.2, 1.6, -1.9, -1.57, 0.3),
    "ur5": (0.0, -1.2, 1.6, -1.9, -1.57, 0.3),
    "ur10": (0.0, -1.2, 1.6, -1.9, -1.57, 0.3),
    "panda": (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
    "xarm7": (0.0, -0.3, 0.0, 0.8, 0.0, 1.1, 0.0),
}


def paper_reference_at(h, amplitude):
    """The paper's reference moved and turned so that it starts at the pose ``h``."""
    return PaperTrajectory.starting_at(h, amplitude)


def test_every_builtin_robot_has_a_comfortable_home_here():
    assert set(HOMES) == set(dqlqr.robot.BUILTINS)
    for name, home in HOMES.items():  # the homes the robots carry (--robot NAME starts there)
        assert dqlqr.robot.BUILTINS[name].home == home


@pytest.mark.parametrize("name", list(HOMES))
def test_every_builtin_robot_tracks_the_paper_style_reference_in_its_workspace(name):
    robot = dqlqr.load_robot(name)
    home = np.array(HOMES[name])
    ref = paper_reference_at(robot.pose(home), 0.05 if name == "ur3" else 0.1)
    np.testing.assert_allclose(ref.sample(0.0)[0], robot.pose(home), atol=1e-12)
    q0 = home + 0.1 * np.where(np.arange(robot.nq) % 2 == 0, 1.0, -1.0)
    horizon = 1.5
    lqr = LQRController(plan(ref, Weights(q=1.0, r=0.001), horizon, STEP))
    runs = [simulate(robot, q0, ref, c, horizon, STEP) for c in (lqr, kff())]
    e_lqr, e_kff = (error_norm(tr) for tr in runs)
    assert e_lqr[0] > 0.05
    # LQR settles on the same tracking error for every arm (the plan knows no robot) ...
    window = (runs[0].t >= 0.6) & (runs[0].t <= 1.2)
    assert e_lqr[window].max() < 0.011
    # ... and K+FF with the exact feed-forward converges onto the reference (what remains is
    # the feed-forward held over each 1 ms step, and for the UR3 a brush with a singularity)
    assert e_kff[-1] < 2.5e-3 and e_kff[-1] < e_kff[0] / 50
    if robot.nv > 6:  # sigma_min of a 7-joint arm is the 6th singular value, not the zero 7th
        assert runs[0].sigma_min.min() > 0.05


def test_a_redundant_arm_is_not_damped_for_its_null_space():
    # N of a 7-joint arm is 8 x 7 of rank 6: its 7th singular value is zero by construction
    panda = dqlqr.load_robot("panda")
    h, J = panda.pose_and_jacobian(np.array(HOMES["panda"]))
    N = dq.hminus(h) @ dq.C8 @ J
    s = np.linalg.svd(N, compute_uv=False)
    assert s[5] > 0.1 and s[6] < 1e-12
    b = N @ np.random.default_rng(0).normal(size=7)
    x, s_min = Pseudoinverse().solve(N, b)
    assert s_min == pytest.approx(s[5])
    np.testing.assert_allclose(x, np.linalg.pinv(N, rcond=1e-10) @ b, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", ["panda", "xarm7"])
def test_the_posture_term_moves_a_redundant_arm_home_without_moving_the_tool(name):
    robot = dqlqr.load_robot(name)
    home = np.array(HOMES[name])
    # walk 0.4 rad along the self-motion (null space) from home: the tool barely moves
    q0 = home.copy()
    for _ in range(40):
        _, J = robot.pose_and_jacobian(q0)
        v = np.linalg.svd(J)[2][-1]
        q0 = q0 + 0.01 * v * (1.0 if v @ (q0 - home) >= 0 else -1.0)
    assert np.abs(q0 - home).max() > 0.1
    hold = ConstantTrajectory(robot.pose(home))
    free = simulate(robot, q0, hold, kff(), 2.0, STEP)
    posture = NullspacePosture(home, gain=5.0)
    pulled = simulate(robot, q0, hold, kff(), 2.0, STEP, posture=posture)
    assert np.abs(free.q[-1] - home).max() > 0.1  # the task alone leaves the self-motion alone
    assert np.abs(pulled.q[-1] - home).max() < 1e-3
    assert error_norm(pulled)[-1] < 1e-6 and error_norm(pulled).max() < 2 * error_norm(free)[0]
    assert pulled.meta["posture"] == {"q_home": list(home), "gain": 5.0}


def test_the_posture_term_does_not_disturb_tracking():
    panda = dqlqr.load_robot("panda")
    home = np.array(HOMES["panda"])
    ref = paper_reference_at(panda.pose(home), 0.1)
    q0 = home + 0.05
    runs = [
        simulate(panda, q0, ref, kff(), 1.0, STEP, posture=p)
        for p in (None, NullspacePosture(home, gain=2.0))
    ]
    # exact in continuous time; the 1 ms steps along the curved self-motion leave a trace
    assert np.abs(runs[1].e - runs[0].e).max() < 2e-4 < 0.02 * error_norm(runs[0]).max()
    assert np.linalg.norm(runs[1].q[-1] - home) < np.linalg.norm(runs[0].q[-1] - home)


def test_a_continuous_joint_works_through_integrate_and_its_pose_sign_never_jumps(
    comau, paper_lqr_schedule, tmp_path
):
    # the COMAU with joint 4 continuous: q holds (cos, sin) for it, nq = 7, nv = 6
    text = (dqlqr.robot.urdf_dir() / "comau_smart_six.urdf").read_text()
    urdf = tmp_path / "comau_continuous.urdf"
    urdf.write_text(
        text.replace('name="joint_4" type="revolute"', 'name="joint_4" type="continuous"')
    )
    arm = dqlqr.load_robot(urdf=urdf, frame="tool")
    assert (arm.nq, arm.nv) == (7, 6)

    def as_continuous(q):
        return np.concatenate([q[:3], [np.cos(q[3]), np.sin(q[3])], q[4:]])

    q0 = THETA0 + [0, 0, 0, 0, 0, 0.3]
    c = LQRController(paper_lqr_schedule)
    revolute = simulate(comau, q0, PaperTrajectory(), c, 3.0, STEP)
    continuous = simulate(arm, as_continuous(q0), PaperTrajectory(), c, 3.0, STEP)
    # joint 4 turns past -pi, where its (cos, sin) angle wraps and the adapter's sign flips ...
    assert revolute.q[:, 3].min() < -np.pi
    h_end = arm.pose(continuous.q[-1])
    np.testing.assert_allclose(h_end, -continuous.h[-1], atol=1e-12)
    # ... but the run keeps h continuous, so it is the revolute arm's run
    for name in ("h", "e", "u", "qdot"):
        np.testing.assert_allclose(getattr(continuous, name), getattr(revolute, name), atol=1e-9)
    np.testing.assert_allclose(continuous.q[:, 3] ** 2 + continuous.q[:, 4] ** 2, 1.0, atol=1e-12)


# --------------------------------------------------------- gains the sampled loop can follow


def test_an_accurate_stiff_plan_is_refused_where_the_1_ms_loop_cannot_follow_it(comau):
    # r = 1e-8: lsoda plans it accurately, but the gain R^-1 P reaches sqrt(q / r) = 1e4 1/s,
    # and joints that follow each command for 1 ms multiply the error by 1 - 10 = -9 a step
    horizon = 1.5
    weights = Weights.paper(r=1e-8)
    coarse = LQRController(plan(PaperTrajectory(), weights, horizon, STEP, solver="lsoda"))
    with pytest.raises(RunError, match=r"lambda_max\(R\^-1 P\) .* = 1e\+04 1/s .* got 10; use "
                       r"a step below 0\.0002 s"):  # fmt: skip
        simulate(comau, THETA0, PaperTrajectory(), coarse, horizon, STEP)
    fine = LQRController(plan(PaperTrajectory(), weights, horizon, 1e-4, solver="lsoda"))
    trace = simulate(comau, THETA0, PaperTrajectory(), fine, horizon, 1e-4)
    assert error_norm(trace)[trace.t >= 1.0].max() < 1e-4  # the stiff LQR tracks tightly


def test_a_proportional_gain_the_loop_cannot_follow_is_refused(comau):
    with pytest.raises(RunError, match=r"k = 2000 1/s needs step \* gain < 2, got 2"):
        simulate(comau, THETA0, PaperTrajectory(), ProportionalController(2000.0), 0.01, STEP)
    trace = simulate(comau, THETA0, PaperTrajectory(), ProportionalController(1500.0), 0.01, STEP)
    assert np.all(np.isfinite(trace.qdot))
