"""The closed loop and its Trace: grid, integration, files, divergence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.control import LQRController, ProportionalController
from dqlqr.errors import InputError, RunError
from dqlqr.grid import time_grid
from dqlqr.loop import Trace, simulate
from dqlqr.paper import THETA0
from dqlqr.planner import Schedule, plan
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights


@pytest.fixture(scope="module")
def short_lqr(comau):
    schedule = plan(PaperTrajectory(), Weights.paper(r=0.01), horizon=0.3, step=0.001)
    return schedule, simulate(comau, THETA0, PaperTrajectory(), LQRController(schedule), 0.3, 0.001)


def test_trace_rows_follow_the_joint_update(comau, short_lqr):
    _, trace = short_lqr
    assert trace.t.shape == (301,) and trace.q.shape == (301, 6) and trace.u.shape == (301, 8)
    np.testing.assert_allclose(trace.t, np.arange(301) * 0.001, atol=1e-15)
    # q_{k+1} = q_k + step * qdot_k (revolute arm: integrate is plain addition)
    np.testing.assert_allclose(trace.q[1:], trace.q[:-1] + 0.001 * trace.qdot[:-1], atol=1e-14)
    # h_k is the robot's pose at q_k, and e_k the invariant error against h_d(t_k)
    k = 137
    np.testing.assert_allclose(trace.h[k], comau.pose(trace.q[k]), atol=1e-14)
    h_d, _ = PaperTrajectory().sample(trace.t[k])
    np.testing.assert_allclose(trace.h_d[k], h_d, atol=1e-15)
    assert np.all(trace.sigma_min > 0)


def test_saved_and_loaded_schedule_gives_the_identical_simulation(comau, short_lqr, tmp_path):
    schedule, trace = short_lqr
    schedule.save(tmp_path / "s.npz")
    again = simulate(
        comau,
        THETA0,
        PaperTrajectory(),
        LQRController(Schedule.load(tmp_path / "s.npz")),
        0.3,
        0.001,
    )
    for name in ("q", "qdot", "h", "e", "u"):
        np.testing.assert_array_equal(getattr(again, name), getattr(trace, name))
    assert again.meta["metrics"] == trace.meta["metrics"]


def test_trace_npz_and_csv_round_trip(short_lqr, tmp_path):
    _, trace = short_lqr
    trace.save(tmp_path / "t.npz")
    back = Trace.load(tmp_path / "t.npz")
    for name in ("t", "q", "qdot", "h", "h_d", "e", "u", "sigma_min", "u_arm"):
        np.testing.assert_array_equal(getattr(back, name), getattr(trace, name))
    assert back.records == {}  # u_arm is a field of its own, not a plant record
    assert back.meta["metrics"] == trace.meta["metrics"]
    assert back.meta["robot"] == {"name": "comau_smart_six", "frame": "tool"}
    trace.save_csv(tmp_path / "t.csv")
    header = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    table = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    assert header[:2] == ["t", "q_0"] and header[-1] == "sigma_min"
    assert table.shape == (301, 1 + 6 + 6 + 8 * 4 + 1)
    np.testing.assert_array_equal(table[:, header.index("u_3")], trace.u[:, 3])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.npz"]  # no temp files


def test_recorded_arm_velocity_is_minus_n_qdot_and_gives_the_cost(comau, short_lqr, tmp_path):
    """The loop's ``u_arm`` against ``-N qdot`` recomputed from the kinematics at the trace's
    ``q``, and a trace file without it (written before it was recorded) costs the same."""
    _, trace = short_lqr
    robot = comau
    for k in (0, 1, 150, 300):
        _, J = robot.pose_and_jacobian(trace.q[k], side_of=trace.h[k])
        N = dq.hminus_c8(trace.h_d[k]) @ J
        np.testing.assert_allclose(trace.u_arm[k], -N @ trace.qdot[k], rtol=0, atol=1e-13)
    assert not np.allclose(trace.u_arm, trace.u, atol=1e-6)  # the projection of the command
    weights = Weights.paper(r=0.01)
    J_cost = dqlqr.cost(trace, weights, robot)
    arrays = dict(np.load(_saved(trace, tmp_path)))
    del arrays["u_arm"]
    np.savez(tmp_path / "old.npz", **arrays)
    old = Trace.load(tmp_path / "old.npz")
    assert old.u_arm is None
    assert dqlqr.cost(old, weights, robot) == pytest.approx(J_cost, rel=1e-12)
    arrays["u_arm"] = trace.u_arm[:-1]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match=r"bad\.npz: field 'u_arm' has the wrong shape"):
        Trace.load(tmp_path / "bad.npz")


def _saved(trace: Trace, folder: Path) -> Path:
    path = folder / "t.npz"
    trace.save(path)
    return path


def test_trace_save_into_a_missing_folder_leaves_nothing(short_lqr, tmp_path):
    _, trace = short_lqr
    with pytest.raises(InputError, match="does not exist"):
        trace.save(tmp_path / "nope" / "t.npz")
    assert list(tmp_path.iterdir()) == []


def test_trace_load_refuses_garbage(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(InputError, match=r"bad\.npz"):
        Trace.load(bad)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="lacks the arrays"):
        Trace.load(tmp_path / "other.npz")
    with pytest.raises(InputError, match="does not exist"):
        Trace.load(tmp_path / "absent.npz")


@pytest.mark.parametrize(
    ("horizon", "step", "match"),
    [
        (3.0, 0.0, "step"),
        (3.0, -0.001, "step"),
        (3.0, float("nan"), "step"),
        (float("inf"), 0.001, "horizon"),
        (1.0, 0.3, "does not divide"),
    ],
)
def test_bad_grid(horizon, step, match):
    with pytest.raises(InputError, match=match):
        time_grid(horizon, step)


def test_bad_start_configuration(comau):
    with pytest.raises(InputError, match="q0: expected a vector of length 6"):
        simulate(comau, [0.0] * 5, PaperTrajectory(), ProportionalController(), 0.1, 0.001)
    with pytest.raises(InputError, match="not finite"):
        simulate(
            comau,
            [0, 0, float("nan"), 0, 0, 0],
            PaperTrajectory(),
            ProportionalController(),
            0.1,
            0.001,
        )


class _Exploding(ProportionalController):
    """A controller whose command turns non-finite at step 10 (as a diverging law would)."""

    def task_command(self, k, e, h, h_d, dh_d):
        return super().task_command(k, e, h, h_d, dh_d) * (np.inf if k >= 10 else 1.0)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_a_non_finite_command_is_a_run_error_naming_the_time(comau):
    with pytest.raises(RunError, match=r"diverged at t = 0.01 s"):
        simulate(comau, THETA0, PaperTrajectory(), _Exploding(), 0.5, 0.001)
