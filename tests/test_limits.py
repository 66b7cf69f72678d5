"""Joint limits (issue 7): velocity limits scale qdot uniformly, positions are never crossed."""

from __future__ import annotations

import numpy as np
import pytest

import dqlqr
from dqlqr.control import LQRController, ProportionalController
from dqlqr.errors import InputError
from dqlqr.limits import POSITION, VELOCITY, JointLimits
from dqlqr.loop import Trace, simulate
from dqlqr.paper import THETA0
from dqlqr.planner import plan
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights

HORIZON, STEP = 3.0, 0.001


@pytest.fixture(scope="module")
def k_runs(comau):
    """The paper's K run (k = 10), free as in the paper and with the URDF's limits."""
    free = simulate(comau, THETA0, PaperTrajectory(), ProportionalController(10.0), HORIZON, STEP)
    limited = simulate(
        comau,
        THETA0,
        PaperTrajectory(),
        ProportionalController(10.0),
        HORIZON,
        STEP,
        limits=JointLimits.from_robot(comau, method="scale"),
    )
    return free, limited


def test_the_papers_k_run_exceeds_the_comaus_rated_speeds_and_the_report_says_so(comau, k_runs):
    free, _ = k_runs
    vmax = comau.velocity_limits
    assert np.abs(free.qdot).max() > 17.0  # joint 4 peaks at 17.5 rad/s, rated 7.85
    report = free.meta["limits"]
    assert report["enforced"] is False
    assert report["velocity_limited_steps"] == report["position_limited_steps"] == 0
    over = int(np.count_nonzero(np.any(np.abs(free.qdot[:-1]) > vmax, axis=1)))
    assert report["steps_over_urdf_velocity_limits"] == over > 100
    assert not np.any(free.limit_flags)


def test_velocity_limits_scale_qdot_uniformly_keeping_its_direction(comau, k_runs):
    _, limited = k_runs
    vmax = comau.velocity_limits
    assert np.all(np.abs(limited.qdot) <= vmax * (1 + 1e-12))
    report = limited.meta["limits"]
    assert report["enforced"] is True and report["source"] == "urdf"
    flagged = np.flatnonzero(limited.limit_flags[:-1] & VELOCITY)
    assert report["velocity_limited_steps"] == flagged.size > 100
    assert report["steps_over_urdf_velocity_limits"] == 0
    # at a flagged step, the joint velocity is the controller's command scaled by one factor
    controller = ProportionalController(10.0)
    for k in flagged[:: max(1, flagged.size // 10)]:
        h, J = comau.pose_and_jacobian(limited.q[k])
        h_d, dh_d = PaperTrajectory().sample(limited.t[k])
        wanted = controller.command(int(k), h, J, h_d, dh_d).qdot
        ratio = np.max(np.abs(wanted) / vmax)
        assert ratio > 1
        np.testing.assert_allclose(limited.qdot[k], wanted / ratio, rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(limited.qdot[k]) / vmax) == pytest.approx(1.0)


def test_the_limited_run_still_converges(k_runs):
    free, limited = k_runs
    assert limited.meta["metrics"]["error"] > free.meta["metrics"]["error"]  # slower start
    e_free, e_lim = (np.linalg.norm(tr.e, axis=1) for tr in (free, limited))
    late = free.t >= 2.0
    np.testing.assert_allclose(e_lim[late], e_free[late], atol=1e-6)


def test_position_limits_are_never_crossed(comau):
    # the paper's LQR run takes joint 2 to 0.76 rad, joint 4 to 3.83 and joint 5 down to 0.78
    upper, lower = comau.upper_limits, comau.lower_limits
    upper[1], upper[3], lower[4] = 0.6, 3.5, 1.0
    schedule = plan(PaperTrajectory(), Weights.paper(r=0.001), HORIZON, STEP)
    free = simulate(comau, THETA0, PaperTrajectory(), LQRController(schedule), HORIZON, STEP)
    assert free.q[:, 1].max() > 0.7 and free.q[:, 3].max() > 3.8 and free.q[:, 4].min() < 0.8
    limits = JointLimits.from_robot(comau, upper=upper, lower=lower, method="scale")
    trace = simulate(
        comau, THETA0, PaperTrajectory(), LQRController(schedule), HORIZON, STEP, limits=limits
    )
    assert np.all(trace.q <= upper) and np.all(trace.q >= lower)
    # it runs along the limits: joints 2 and 4 stop exactly on them
    assert np.count_nonzero(trace.q[:, 3] == 3.5) > 100
    assert np.count_nonzero(trace.q[:, 1] == 0.6) > 100
    report = trace.meta["limits"]
    assert report["source"] == "scenario" and report["position"] is True
    assert report["position_limited_steps"] == np.count_nonzero(trace.limit_flags[:-1] & POSITION)
    assert report["position_limited_steps"] > 100
    assert np.all(np.abs(trace.qdot) <= comau.velocity_limits * (1 + 1e-12))


def test_apply_lands_exactly_on_a_limit_and_cuts_only_that_joint(comau):
    upper = comau.upper_limits
    upper[0] = 0.1
    limits = JointLimits.from_robot(comau, velocity=False, upper=upper)
    q = np.array(THETA0) + [0.1 - 3e-4, 0, 0, 0, 0, 0]
    qdot = np.array([1.0, 0.5, -0.5, 0.0, 0.2, 0.0])
    out, flags = limits.apply(q, qdot, 0.001)
    assert flags == POSITION
    assert q[0] + out[0] * 0.001 <= 0.1 and out[0] == pytest.approx(0.3)
    np.testing.assert_array_equal(out[1:], qdot[1:])
    assert qdot[0] == 1.0  # the caller's array is left alone
    on_limit = q.copy()
    on_limit[0] = 0.1
    out, flags = limits.apply(on_limit, qdot, 0.001)
    assert out[0] == 0.0 and flags == POSITION
    out, flags = limits.apply(on_limit, -qdot, 0.001)  # moving away from it is free
    assert flags == 0 and out[0] == -1.0


def test_a_start_outside_the_position_limits_is_refused(comau):
    upper = comau.upper_limits
    upper[4] = 1.0  # theta0 has joint 5 at pi/2
    limits = JointLimits.from_robot(comau, upper=upper)
    with pytest.raises(InputError, match=r"q0: joint 'joint_5' = 1.5708 is outside .*1\]"):
        simulate(
            comau, THETA0, PaperTrajectory(), ProportionalController(), 0.01, STEP, limits=limits
        )


def test_velocity_limits_from_the_scenario_replace_the_urdfs(comau):
    limits = JointLimits.from_robot(comau, velocity=[1.0] * 6, position=False)
    trace = simulate(
        comau, THETA0, PaperTrajectory(), ProportionalController(), 0.3, STEP, limits=limits
    )
    assert np.abs(trace.qdot).max() == pytest.approx(1.0)
    assert trace.meta["limits"]["source"] == "scenario"
    assert trace.meta["limits"]["velocity"] == [1.0] * 6
    half = JointLimits.from_robot(comau, velocity_scale=0.5)
    np.testing.assert_allclose(half.velocity, 0.5 * comau.velocity_limits)
    for bad in ([1.0] * 5, [1.0, 2.0, 3.0, 4.0, 5.0, 0.0]):
        with pytest.raises(InputError, match="velocity limits"):
            JointLimits.from_robot(comau, velocity=bad)


def test_limit_flags_survive_the_trace_file(comau, k_runs, tmp_path):
    _, limited = k_runs
    limited.save(tmp_path / "t.npz")
    back = Trace.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.limit_flags, limited.limit_flags)
    assert back.meta["limits"] == limited.meta["limits"]


def test_the_papers_reproduction_runs_without_limits():
    # the paper's MATLAB simulation had none: Table I is reproduced with the arm unconstrained
    # the README's count (152 of 3000 steps) is the 1 ms reading's (16 of 300 at 10 ms)
    case = dqlqr.paper.Case("k", 10.0)
    (trace,) = dqlqr.paper.run((case,), step=dqlqr.paper.STEP_1MS).values()
    assert trace.meta["limits"]["enforced"] is False
    assert trace.meta["limits"]["steps_over_urdf_velocity_limits"] > 100
