"""The constrained step (issue 21): limits and obstacles through the QP, against ground truth
from outside the stage (Pinocchio's kinematics recomputed from the trace, a second QP solver,
the unconstrained run)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import quadprog
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.constraints import (
    REGULARISATION,
    ConstraintStage,
    Plane,
    QPSolver,
    Sphere,
    installed_solvers,
)
from dqlqr.control import FeedforwardController
from dqlqr.errors import InputError, ScenarioError
from dqlqr.limits import RELAXED, SOLVED, JointLimits
from dqlqr.loop import Trace, simulate, simulate_many
from dqlqr.scenario import load_scenario
from reference_motion import UR5_Q0, ur5_motion, wobble

HORIZON, STEP = 1.0, 1e-3
MARGIN = 0.02
#: The UR5's reference circle reaches x = 0.404 m: this wall (x >= 0.46) is crossed by 5.6 cm.
WALL = Plane(name="wall", point=[0.46, 0.0, 0.0], normal=[1.0, 0.0, 0.0], margin=MARGIN)
#: A ball of radius 6 cm centred on the reference path (at t = 0.7 s).
BALL = Sphere(name="ball", center=[0.445, 0.190, 0.244], radius=0.06, margin=MARGIN)


@pytest.fixture(scope="module")
def ur5():
    return dqlqr.load_robot("ur5")


@pytest.fixture(scope="module")
def motion():
    return ur5_motion()


def run(robot, motion, **options) -> Trace:
    return simulate(
        robot, np.array(UR5_Q0), motion, FeedforwardController(20.0), HORIZON, STEP, **options
    )


@pytest.fixture(scope="module")
def free(ur5, motion) -> Trace:
    return run(ur5, motion)


def pinocchio_points(robot, q: np.ndarray, frame: str) -> np.ndarray:
    """World positions of ``frame``'s origin along ``q (K, nq)``, by Pinocchio alone."""
    model = robot.model
    data = model.createData()
    fid = model.getFrameId(frame)
    out = np.empty((q.shape[0], 3))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        out[k] = data.oMf[fid].translation
    return out


# --------------------------------------------------------------------------- obstacles


@pytest.mark.parametrize("obstacle", [WALL, BALL], ids=["plane", "sphere"])
def test_the_constrained_run_keeps_the_margin_that_the_free_run_crosses(
    ur5, motion, free, obstacle
) -> None:
    p_free = pinocchio_points(ur5, free.q, "tool0")
    assert obstacle.distance(p_free, 0.0).min() < MARGIN - 0.05  # crossed by 5 cm and more
    trace = run(ur5, motion, obstacles=[obstacle])
    d = obstacle.distance(pinocchio_points(ur5, trace.q, "tool0"), 0.0)
    # the discrete-time bound: d_{k+1} - margin >= (1 - eta tau)(d_k - margin) + O(tau^2);
    # measured here, the distance never goes below the margin at all (min 0.02015 m)
    assert d.min() >= MARGIN - 1e-3
    assert d.min() >= MARGIN - 1e-6
    np.testing.assert_allclose(trace.records["distances"][:, 0], d, atol=1e-12)
    report = trace.meta["constraints"]
    assert report["obstacles"][0]["min_distance"] == pytest.approx(d.min(), abs=1e-12)
    assert report["active_steps"] > 100 and report["infeasible_steps"] == 0
    assert trace.meta["metrics"]["error"] > free.meta["metrics"]["error"]  # it had to give way


def test_an_obstacle_never_approached_leaves_the_run_bit_for_bit(ur5, motion, free) -> None:
    far = Plane(name="floor", point=[0.0, 0.0, -0.5], normal=[0.0, 0.0, 1.0], margin=0.02)
    limits = JointLimits.from_robot(ur5)  # the URDF's: never reached on this motion
    trace = run(ur5, motion, obstacles=[far], limits=limits)
    assert trace.meta["constraints"]["active_steps"] == 0
    for name in ("q", "qdot", "e", "u"):
        np.testing.assert_array_equal(getattr(trace, name), getattr(free, name))
    assert trace.meta["metrics"]["error"] == free.meta["metrics"]["error"]
    assert trace.meta["metrics"]["velocity"] == free.meta["metrics"]["velocity"]


def test_an_obstacle_that_is_not_avoided_is_only_measured(ur5, motion, free) -> None:
    seen = Plane(name="wall", point=[0.46, 0, 0], normal=[1, 0, 0], margin=0.02, avoid=False)
    trace = run(ur5, motion, obstacles=[seen])
    np.testing.assert_array_equal(trace.q, free.q)
    d = seen.distance(pinocchio_points(ur5, free.q, "tool0"), 0.0)
    assert trace.meta["constraints"]["obstacles"][0]["min_distance"] == pytest.approx(d.min())


def test_arm_spheres_on_named_frames_with_radii(ur5, motion) -> None:
    ball = Sphere(
        name="ball",
        center=BALL.center,
        radius=0.04,
        margin=0.01,
        frames=("tool0", "wrist_2_link"),
        radii=(0.03, 0.05),
    )
    trace = run(ur5, motion, obstacles=[ball])
    for j, (frame, radius) in enumerate(zip(ball.frames, ball.radii, strict=True)):
        d = ball.distance(pinocchio_points(ur5, trace.q, frame), radius)
        np.testing.assert_allclose(trace.records["distances"][:, j], d, atol=1e-12)
        assert d.min() >= ball.margin - 1e-3


# --------------------------------------------------------------------------- joint limits


@pytest.mark.parametrize("method", ["qp", "scale"])
def test_a_tightened_joint_limit_is_never_crossed(ur5, motion, free, method) -> None:
    upper = ur5.upper_limits.copy()
    upper[2] = 1.9  # the free run takes the elbow to 2.13 rad
    lower = ur5.lower_limits.copy()
    lower[4] = -1.7  # and the wrist to -1.80 rad
    assert free.q[:, 2].max() > 2.0 and free.q[:, 4].min() < -1.75
    limits = JointLimits.from_robot(ur5, upper=upper, lower=lower, method=method)
    trace = run(ur5, motion, limits=limits)
    assert trace.q[:, 2].max() <= 1.9 + 1e-9
    assert trace.q[:, 4].min() >= -1.7 - 1e-9
    assert np.all(np.abs(trace.qdot) <= ur5.velocity_limits * (1 + 1e-12))
    assert trace.meta["limits"]["position_limited_steps"] > 0
    assert trace.meta["limits"]["method"] == method


def test_position_gain_keeps_a_fraction_of_the_way(ur5, motion) -> None:
    upper = ur5.upper_limits.copy()
    upper[2] = 1.9
    limits = JointLimits.from_robot(ur5, upper=upper, position_gain=0.2)
    trace = run(ur5, motion, limits=limits)
    gap = 1.9 - trace.q[:-1, 2]
    # each step covers at most gamma of the remaining way: gap_{k+1} >= (1 - gamma) gap_k
    assert np.all(gap[1:] >= 0.8 * gap[:-1] - 1e-12)
    assert trace.q[:, 2].max() <= 1.9


def test_acceleration_limits_hold(ur5, motion, free) -> None:
    a = np.full(6, 20.0)
    limits = JointLimits.from_robot(ur5, acceleration=a)
    trace = run(ur5, motion, limits=limits)
    dqdot = np.diff(np.vstack((np.zeros(6), trace.qdot[:-1])), axis=0)
    assert np.abs(np.diff(free.qdot[:-1], axis=0)).max() > 20.0 * STEP  # the free run is faster
    assert np.all(np.abs(dqdot) <= a * STEP * (1 + 1e-9) + 1e-12)
    assert trace.meta["limits"]["acceleration_limited_steps"] > 0


# ------------------------------------------------------------------- the QP, another solver


def test_active_steps_satisfy_every_row_and_match_a_second_solver(ur5, motion) -> None:
    upper = ur5.upper_limits.copy()
    upper[2] = 1.9
    limits = JointLimits.from_robot(ur5, upper=upper, velocity_scale=0.8)
    trace = run(ur5, motion, limits=limits, obstacles=[WALL, BALL])
    solved = np.flatnonzero(trace.limit_flags[:-1] & SOLVED)
    assert solved.size > 100
    vmax = ur5.velocity_limits * 0.8
    checked = 0
    for k in solved[::7]:
        q, x, b = trace.q[k], trace.qdot[k], -trace.u[k]
        _, J = ur5.pose_and_jacobian(q, side_of=trace.h[k])
        N = dq.hminus(trace.h_d[k]) @ dq.C8 @ J
        # the rows, recomputed from Pinocchio: position, velocity, the two obstacles
        lo = np.maximum((ur5.lower_limits - q) / STEP, -vmax)
        hi = np.minimum((upper - q) / STEP, vmax)
        model, data = ur5.model, ur5.model.createData()
        fid = model.getFrameId("tool0")
        Jp = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        pin.framesForwardKinematics(model, data, q)
        p = data.oMf[fid].translation
        rows, c = [], []
        for obs in (WALL, BALL):
            g = (
                obs.normal
                if isinstance(obs, Plane)
                else (p - obs.center) / np.linalg.norm(p - obs.center)
            )
            d = float(obs.distance(p[None], 0.0)[0])
            rows.append(-g @ Jp)
            c.append(obs.gain * (d - obs.margin))
        A, c = np.array(rows), np.array(c)
        assert np.all(x <= hi + 1e-9) and np.all(x >= lo - 1e-9)
        assert np.all(A @ x <= c + 1e-7)
        # quadprog, called here on its own: min 1/2 x'Hx - a'x s.t. C'x >= b0
        H = N.T @ N + REGULARISATION * np.eye(6)
        C = np.vstack((-np.eye(6), np.eye(6), -A)).T
        b0 = np.concatenate((-hi, lo, -c))
        y = quadprog.solve_qp(H, N.T @ b, C, b0, 0)[0]
        r_ours, r_theirs = np.linalg.norm(N @ x - b), np.linalg.norm(N @ y - b)
        assert r_ours == pytest.approx(r_theirs, rel=1e-6)
        checked += 1
    assert checked > 10


def test_a_solved_step_keeps_the_posture_term_on_a_redundant_arm() -> None:
    """With a [posture], the QP's regularisation pulls towards the posture's null-space
    velocity p (f = -N'b - lambda p): quadprog on that objective, rows from Pinocchio, gives
    the recorded qdot; and the posture moves the arm at solved steps, unlike a QP without it."""
    from dqlqr.posture import NullspacePosture

    panda = dqlqr.load_robot("panda")
    home = np.asarray(panda.home, dtype=float)
    h = panda.pose(home)
    motion = wobble(h[:4], dq.translation(h), radius=0.1)
    p0 = dq.translation(h)
    wall = Plane(name="wall", point=p0 + [0.0, 0.06, 0.0], normal=[0.0, -1.0, 0.0], margin=0.02)
    posture = NullspacePosture(q_home=home + 0.3, gain=5.0)
    ctrl = FeedforwardController(20.0)
    trace = simulate(panda, home, motion, ctrl, 1.0, STEP, posture=posture, obstacles=[wall])
    solved = np.flatnonzero(trace.limit_flags[:-1] & SOLVED)
    assert solved.size > 100
    stage = ConstraintStage(panda, None, [wall], 1, 2, STEP)
    pulled = 0.0
    for k in solved[::9]:
        q, x, b = trace.q[k], trace.qdot[k], -trace.u[k]
        _, J = panda.pose_and_jacobian(q, side_of=trace.h[k])
        N = dq.hminus(trace.h_d[k]) @ dq.C8 @ J
        p = posture.velocity(panda, q, J)
        _, _, _, _, A, c = stage.problem(q, N, b)  # no limits: the obstacle row alone
        H = N.T @ N + REGULARISATION * np.eye(panda.nv)
        C = -A.T  # quadprog: C'x >= b0, min 1/2 x'Hx - a'x, a = N'b + lambda p
        y = quadprog.solve_qp(H, N.T @ b + REGULARISATION * p, C, -c, 0)[0]
        np.testing.assert_allclose(x, y, atol=1e-7 * (1.0 + np.abs(y).max()))
        z = quadprog.solve_qp(H, N.T @ b, C, -c, 0)[0]  # the QP without the posture
        pulled = max(pulled, float(p @ (y - z)) / float(p @ p))
    assert pulled > 0.5  # the posture's motion is taken at solved steps


def test_daqp_reads_a_strided_matrix_right() -> None:
    """daqp reads its arrays as C-contiguous without checking (a block of a larger matrix gave
    garbage with a success flag): the backend must hand it contiguous copies."""
    rng = np.random.default_rng(3)
    M = rng.normal(size=(8, 7))
    G = M.T @ M + np.eye(7)
    H, f = G[:6, :6], G[:6, 6]  # strided views
    assert not H.flags.c_contiguous and not f.flags.c_contiguous
    A = rng.normal(size=(2, 6))
    lo, hi, c = -0.1 * np.ones(6), 0.1 * np.ones(6), np.array([0.05, 0.02])
    x = QPSolver("daqp").solve(H, f, lo, hi, A, c)
    y = QPSolver("quadprog").solve(np.ascontiguousarray(H), f.copy(), lo, hi, A, c)
    assert x is not None and y is not None
    np.testing.assert_allclose(x, y, atol=1e-9)


def test_the_velocity_box_far_from_the_limits_is_the_general_box_bit_for_bit(ur5, motion) -> None:
    """Far from every position limit the stage keeps the velocity box as it is instead of
    making the box (class notes): the same bits as the general box, step by step."""
    upper = ur5.upper_limits.copy()
    upper[2] = 1.9  # near this one at some steps: both ways are taken
    limits = JointLimits.from_robot(ur5, upper=upper, velocity_scale=0.8)
    trace = run(ur5, motion, limits=limits, obstacles=[WALL, BALL])
    solved = np.flatnonzero(trace.limit_flags[:-1] & SOLVED)
    shortcut = ConstraintStage(ur5, limits, [WALL, BALL], 1, trace.q.shape[0], STEP)
    general = ConstraintStage(ur5, limits, [WALL, BALL], 1, trace.q.shape[0], STEP)
    general._velocity_box = False  # the general box at every step
    far = 0
    for k in solved:
        q, b = trace.q[k], -trace.u[k]
        _, J = ur5.pose_and_jacobian(q, side_of=trace.h[k])
        N = dq.hminus(trace.h_d[k]) @ dq.C8 @ J
        x0 = np.linalg.lstsq(N, b, rcond=None)[0]
        xa, fa = shortcut.step_one(int(k), q, x0.copy(), N, b)
        xb, fb = general.step_one(int(k), q, x0.copy(), N, b)
        assert fa == fb
        np.testing.assert_array_equal(xa, xb)
        far += shortcut._box_is_velocity[0]
    assert 10 < far < solved.size  # both ways were taken


@pytest.mark.parametrize("name", [s for s in installed_solvers() if s != "daqp"][:3])
def test_every_installed_backend_gives_the_same_run(ur5, motion, name) -> None:
    base = run(ur5, motion, obstacles=[WALL])
    limits = JointLimits.from_robot(ur5, solver=name)
    other = run(ur5, motion, obstacles=[WALL], limits=limits)
    assert other.meta["constraints"]["solver"] == name
    np.testing.assert_allclose(other.q, base.q, atol=1e-6)


def test_a_batch_of_constrained_runs_equals_each_run_alone(ur5, motion) -> None:
    starts = np.array([UR5_Q0, np.array(UR5_Q0) + 0.02])
    ctrls = [FeedforwardController(20.0), FeedforwardController(10.0)]
    limits = JointLimits.from_robot(ur5, velocity_scale=0.8)
    batch = simulate_many(
        ur5, starts, motion, ctrls, HORIZON, STEP, limits=limits, obstacles=[WALL]
    )
    for i, c in enumerate(ctrls):
        alone = simulate(ur5, starts[i], motion, c, HORIZON, STEP, limits=limits, obstacles=[WALL])
        np.testing.assert_allclose(batch[i].q, alone.q, atol=1e-9)
        np.testing.assert_allclose(
            batch[i].records["distances"], alone.records["distances"], atol=1e-9
        )


# -------------------------------------------------------------------------- infeasible


def test_infeasible_rows_relax_the_obstacle_never_the_box(ur5) -> None:
    """The tool inside the margin of a wall and joints allowed 0.01 rad/s: no qdot in the box
    satisfies the obstacle row; the relaxed QP moves away as fast as the box allows."""
    q = np.array(UR5_Q0)
    p = pinocchio_points(ur5, q[None], "tool0")[0]
    wall = Plane(name="w", point=p - [0.01, 0, 0], normal=[1, 0, 0], margin=0.02, gain=10.0)
    limits = JointLimits.from_robot(ur5, velocity=[0.01] * 6)
    stage = ConstraintStage(ur5, limits, [wall], 1, 2, STEP)
    h, J = ur5.pose_and_jacobian(q)
    N = dq.hminus(h) @ dq.C8 @ J
    b = np.zeros(8)  # the task asks nothing: only the obstacle pushes
    flags = np.zeros(1, dtype=np.int8)
    x = stage.apply(0, q[None], np.zeros((1, 6)), N[None], b[None], flags)[0]
    assert flags[0] & RELAXED and flags[0] & SOLVED
    assert np.all(np.isfinite(x)) and np.all(np.abs(x) <= 0.01 + 1e-15)
    # the best the box allows: every joint at its limit in the direction that opens the gap
    model, data = ur5.model, ur5.model.createData()
    Jp = pin.computeFrameJacobian(
        model, data, q, model.getFrameId("tool0"), pin.LOCAL_WORLD_ALIGNED
    )
    Jd = wall.normal @ Jp[:3]
    np.testing.assert_allclose(x, 0.01 * np.sign(Jd), atol=1e-6)
    assert stage.report(0, np.array([flags[0], 0]))["infeasible_steps"] == 1


# ---------------------------------------------------------------------------- property


@st.composite
def worlds(draw, robot_name: str):
    return {
        "seed": draw(st.integers(0, 2**31 - 1)),
        "plane_offset": draw(st.floats(0.03, 0.15)),
        "sphere_offset": draw(st.floats(0.03, 0.15)),
        "radius": draw(st.floats(0.02, 0.1)),
        "tighten": draw(st.floats(0.02, 0.3)),
    }


@pytest.mark.parametrize("robot_name", ["panda", "ur5"])
@settings(
    max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_random_worlds_never_cross_a_limit_or_a_margin(robot_name, data) -> None:
    robot = dqlqr.load_robot(robot_name)
    world = data.draw(worlds(robot_name))
    rng = np.random.default_rng(world["seed"])
    home = robot.home if robot.home is not None else robot.neutral()
    q0 = np.asarray(home, dtype=float) + rng.uniform(-0.2, 0.2, robot.nq)
    q0 = np.clip(q0, robot.lower_limits + 0.05, robot.upper_limits - 0.05)
    model, d = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, d, q0)
    p0 = d.oMf[robot.frame_id].translation.copy()
    # the reference: the start pose moved 0.25 m in a random direction, a plane and a
    # sphere in its way, both outside the margin at the start
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    h0 = robot.pose(q0)
    target = dq.from_pose(dq.rotation(h0), p0 + 0.25 * direction)
    traj = dqlqr.trajectory.FunctionTrajectory(
        lambda t: np.broadcast_to(target, (*np.shape(t), 8)).copy(),
        lambda t: np.zeros((*np.shape(t), 8)),
        name="step",
    )
    margin = 0.02
    plane = Plane(
        name="plane",
        point=p0 + (margin + world["plane_offset"]) * direction,
        normal=-direction,
        margin=margin,
    )
    side = np.cross(direction, rng.normal(size=3))
    side /= np.linalg.norm(side)
    center = p0 + 0.12 * direction + 0.3 * world["sphere_offset"] * side
    gap = np.linalg.norm(center - p0) - margin - 0.01
    ball = Sphere(name="ball", center=center, radius=min(world["radius"], gap), margin=margin)
    j = int(rng.integers(robot.nv))
    upper = robot.upper_limits.copy()
    upper[j] = min(upper[j], q0[j] + world["tighten"])
    lower = robot.lower_limits.copy()
    lower[j] = max(lower[j], q0[j] - world["tighten"])
    limits = JointLimits.from_robot(robot, upper=upper, lower=lower)
    ctrl = dqlqr.ProportionalController(10.0)
    trace = simulate(robot, q0, traj, ctrl, 0.24, 2e-3, limits=limits, obstacles=[plane, ball])
    assert np.all(np.isfinite(trace.q)) and np.all(np.isfinite(trace.qdot))
    assert np.all(trace.q <= upper + 1e-9) and np.all(trace.q >= lower - 1e-9)
    pts = pinocchio_points(robot, trace.q, robot.frame)
    for obs in (plane, ball):
        assert obs.distance(pts, 0.0).min() >= margin - 1e-3


# ---------------------------------------------------------------------------- scenario


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(f'[robot]\nname = "ur5"\nq0 = {list(UR5_Q0)}\n' + text)
    return path


def test_limits_keys_are_read(tmp_path: Path) -> None:
    scn = load_scenario(
        write(
            tmp_path,
            '[limits]\nmethod = "qp"\nsolver = "quadprog"\nposition_gain = 0.5\n'
            "acceleration = [10, 10, 10, 20, 20, 20]\nvelocity_scale = 0.5\n",
        )
    )
    assert scn.limits is not None
    assert (scn.limits.method, scn.limits.solver, scn.limits.position_gain) == (
        "qp",
        "quadprog",
        0.5,
    )
    np.testing.assert_array_equal(scn.limits.acceleration, [10, 10, 10, 20, 20, 20])
    assert load_scenario(write(tmp_path, "[limits]\n")).limits.method == "qp"  # the default


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('method = "clip"', r"\[limits\] method: expected one of \"qp\", \"scale\""),
        ('solver = "gurobi"', r"\[limits\] solver: expected an installed QP solver"),
        ("position_gain = 1.5", r"\[limits\] position_gain: expected a number in \(0, 1\]"),
        ("position_gain = 0", r"\[limits\] position_gain"),
        ("acceleration = [1, 2]", r"\[limits\] acceleration: expected 6 numbers"),
        ("acceleration = [1, 1, 1, 1, 1, -1]", r"\[limits\] acceleration: expected 6 numbers > 0"),
    ],
)
def test_bad_limits_keys(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        load_scenario(write(tmp_path, "[limits]\n" + text + "\n"))


def test_simulate_refuses_a_start_inside_a_margin(ur5, motion) -> None:
    p = pinocchio_points(ur5, np.array(UR5_Q0)[None], "tool0")[0]
    close = Plane(name="close", point=p - [0.01, 0, 0], normal=[1, 0, 0], margin=0.02)
    with pytest.raises(InputError, match="obstacle 'close'"):
        run(ur5, motion, obstacles=[close])


def test_an_unknown_solver_is_refused() -> None:
    with pytest.raises(InputError, match="installed QP solver"):
        QPSolver("no-such-solver")


@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_the_reach_bounds_every_jacobian_column(robot_name) -> None:
    """The Jacobian-free test of a far obstacle rests on |J_p[:, i]| <= reach_i for every q."""
    from dqlqr.constraints import ObstacleRows

    robot = dqlqr.load_robot(robot_name)
    frames = (robot.frame, str(robot.model.names[robot.model.njoints - 3]))  # and a joint's frame
    assert all(robot.model.existFrame(f) for f in frames)
    rows = ObstacleRows(robot, [Plane(name="p", point=[0, 0, -3], frames=frames)])
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = rng.uniform(robot.lower_limits, robot.upper_limits)
        for r, f in enumerate(frames):
            Jp = pin.computeFrameJacobian(
                model, data, q, model.getFrameId(f), pin.LOCAL_WORLD_ALIGNED
            )[:3]
            assert np.all(np.linalg.norm(Jp, axis=0) <= rows.reach[r] + 1e-12)
    assert np.all(np.isfinite(rows.reach))
