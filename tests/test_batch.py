"""One closed loop for one run or many: every run of a batch equals the same run done alone."""

from __future__ import annotations

import numpy as np
import pytest

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.control import (
    Controller,
    FeedforwardController,
    LQRController,
    ProportionalController,
    Pseudoinverse,
)
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import InputError, RunError
from dqlqr.limits import JointLimits
from dqlqr.loop import Trace, simulate, simulate_many
from dqlqr.paper import THETA0 as PAPER_THETA0
from dqlqr.planner import plan
from dqlqr.posture import NullspacePosture
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights

THETA0 = np.array(PAPER_THETA0)
PANDA_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
FIELDS = ("q", "qdot", "h", "h_d", "e", "u", "sigma_min")


#: A batch's ``sigma_min`` is certified within 5e-11 relative of the SVD's (no eigenvalue
#: problem per step, :class:`dqlqr.control.BatchPseudoinverse`); a batch of one's is LAPACK's.
SIGMA_RTOL = 5e-11


def assert_same_run(batched: Trace, alone: Trace, atol: float = 1e-12) -> None:
    """Every recorded array and every metric of the two runs equal to ``atol`` (``sigma_min``
    to :data:`SIGMA_RTOL` unless ``atol`` is 0).

    A run alone (a batch of one, which takes the single-system calls of a real-time step) and
    the same run in a batch round differently: equal to 1e-12. The same run in two batches of
    two runs or more: ``atol=0``, the same bits.
    """
    for name in FIELDS:
        rtol = SIGMA_RTOL if name == "sigma_min" and atol else 0.0
        np.testing.assert_allclose(
            getattr(batched, name), getattr(alone, name), rtol=rtol, atol=atol
        )
    np.testing.assert_array_equal(batched.limit_flags, alone.limit_flags)
    for key, value in alone.meta["metrics"].items():
        rel = SIGMA_RTOL if key == "min_sigma" and atol else atol
        assert batched.meta["metrics"][key] == pytest.approx(value, rel=rel, abs=atol), key
    assert batched.meta["reference_sign"] == alone.meta["reference_sign"]
    assert batched.meta["controller"] == alone.meta["controller"]


def reference_at(h: np.ndarray, amplitude: float) -> PaperTrajectory:
    """The paper's reference moved and turned so that it starts at the pose ``h``."""
    r0 = PaperTrajectory().sample(0.0)[0][:4]
    offset = dq.qmul(h[:4], dq.qconj(r0))
    center = dq.translation(h) - amplitude * np.array([1.0, 1.0, 0.0])
    return PaperTrajectory(center, amplitude, offset / np.linalg.norm(offset))


class SaturatedProportional(Controller):
    """A user's own law, not affine: ``u = -k e`` with ``||u||`` capped (task_command only)."""

    kind = "saturated"

    def __init__(self, k: float, cap: float) -> None:
        super().__init__()
        self.k, self.cap = k, cap

    def task_command(self, k, e, h, h_d, dh_d):
        u = -self.k * e
        n = float(np.linalg.norm(u))
        return u if n <= self.cap else u * (self.cap / n)


class TruncatedPseudoinverse(Pseudoinverse):
    """A user's own pseudo-inverse class: plain least squares by numpy."""

    def solve(self, N, b):
        x = np.linalg.lstsq(N, b, rcond=None)[0]
        return x, float(np.linalg.svd(N, compute_uv=False)[5])


def test_a_mixed_batch_on_a_seven_joint_arm_equals_each_run_alone():
    """LQR, K and K+FF (both feed-forwards), three starts, joint limits and the posture term on
    the Panda (nv = 7: every step by the SVD), in one batch."""
    panda = dqlqr.load_robot("panda")
    ref = reference_at(panda.pose(PANDA_HOME), 0.1)
    horizon, step = 0.25, 0.001
    lqr = LQRController(plan(ref, Weights(q=1.0, r=0.001), horizon, step))
    controllers = [
        lqr,
        ProportionalController(8.0),
        FeedforwardController(10.0, feedforward="current"),
        FeedforwardController(6.0, feedforward="desired"),
        lqr,
        ProportionalController(3.0),
    ]
    rng = np.random.default_rng(3)
    starts = [PANDA_HOME + rng.uniform(-0.15, 0.15, 7) for _ in range(3)]
    q0 = np.array([starts[i % 3] for i in range(len(controllers))])
    options = {
        "limits": JointLimits.from_robot(panda, velocity_scale=0.5, method="scale"),
        "posture": NullspacePosture(PANDA_HOME, gain=2.0),
    }
    batch = simulate_many(panda, q0, ref, controllers, horizon, step, **options)
    for i, c in enumerate(controllers):
        assert_same_run(batch[i], simulate(panda, q0[i], ref, c, horizon, step, **options))
    # the same runs with other batch mates, in another order: the same bits
    again = simulate_many(panda, q0[::-1][:4], ref, controllers[::-1][:4], horizon, step, **options)
    for j, trace in enumerate(again):
        assert_same_run(trace, batch[len(controllers) - 1 - j], atol=0.0)
    assert any(t.meta["limits"]["velocity_limited_steps"] for t in batch)  # the limits engaged


def test_a_batch_with_base_drift_equals_each_run_alone(comau):
    drift = BaseDrift(linear=[0.05, -0.02, 0.01], angular=[0.0, 0.0, 0.1])
    horizon, step = 0.4, 0.001
    traj = PaperTrajectory()
    weights = Weights.paper(r=0.01)
    controllers = [
        LQRController(plan(traj, weights, horizon, step, disturbance=drift)),
        LQRController(plan(traj, weights, horizon, step)),
        ProportionalController(10.0),
        FeedforwardController(10.0),
    ]
    q0 = np.array([THETA0, THETA0 + 0.05, THETA0 - 0.05, THETA0])
    batch = simulate_many(comau, q0, traj, controllers, horizon, step, disturbance=drift)
    for i, c in enumerate(controllers):
        alone = simulate(comau, q0[i], traj, c, horizon, step, disturbance=drift)
        assert_same_run(batch[i], alone)
    pair = simulate_many(
        comau, q0[[3, 0]], traj, [controllers[3], controllers[0]], horizon, step, disturbance=drift
    )
    assert_same_run(pair[0], batch[3], atol=0.0)
    assert_same_run(pair[1], batch[0], atol=0.0)
    # the drift is really there: the poses are the base's pose times the arm's
    k = 200
    h_base = drift.pose(np.array([batch[0].t[k]]))[0]
    h = dq.mul(h_base, comau.pose(batch[0].q[k]))
    assert min(np.abs(batch[0].h[k] - h).max(), np.abs(batch[0].h[k] + h).max()) < 1e-14


def test_users_own_law_and_pseudoinverse_run_in_the_batch(comau):
    """A law that is not affine (task_command per step) and a pseudo-inverse subclass, mixed with
    the library's affine laws, each equal to its run alone."""
    horizon, step = 0.3, 0.001
    traj = PaperTrajectory()
    controllers = [
        SaturatedProportional(10.0, cap=2.0),
        ProportionalController(10.0, pinv=TruncatedPseudoinverse()),
        LQRController(plan(traj, Weights.paper(r=0.05), horizon, step)),
    ]
    batch = simulate_many(comau, THETA0, traj, controllers, horizon, step)
    for c, trace in zip(controllers, batch, strict=True):
        assert_same_run(trace, simulate(comau, THETA0, traj, c, horizon, step))
    # the cap is the user's law's: ||u|| never above it
    assert np.linalg.norm(batch[0].u, axis=1).max() <= 2.0 + 1e-12


def test_runs_on_both_sides_of_the_reference_each_take_their_own_sign(comau):
    """The reference sign is chosen per run, from that run's start pose."""
    horizon, step = 0.2, 0.001
    traj = PaperTrajectory()
    far = THETA0.copy()
    far[5] += 2 * np.pi  # the same pose, the other sign of h(q0)
    q0 = np.array([THETA0, far])
    c = ProportionalController(10.0)
    batch = simulate_many(comau, q0, traj, [c, c], horizon, step)
    assert batch[0].meta["reference_sign"] == -batch[1].meta["reference_sign"]
    for i in range(2):
        assert_same_run(batch[i], simulate(comau, q0[i], traj, c, horizon, step))
    literal = simulate_many(comau, q0, traj, [c, c], horizon, step, align_reference=False)
    assert literal[0].meta["reference_sign"] == literal[1].meta["reference_sign"] == 1.0


class DivergesAt(Controller):
    """A proportional law that returns NaN from step ``k_bad`` on."""

    kind = "diverging"

    def __init__(self, k_bad: int) -> None:
        super().__init__()
        self.k_bad = k_bad

    def task_command(self, k, e, h, h_d, dh_d):
        return np.full(8, np.nan) if k >= self.k_bad else -10.0 * e


def test_a_run_that_fails_is_its_error_and_the_others_complete(comau):
    horizon, step = 0.2, 0.001
    traj = PaperTrajectory()
    too_stiff = ProportionalController(2500.0)  # step * k >= 2: refused before running
    controllers = [ProportionalController(10.0), DivergesAt(50), too_stiff, FeedforwardController()]
    batch = simulate_many(comau, THETA0, traj, controllers, horizon, step, errors="return")
    assert isinstance(batch[1], RunError) and "t = 0.05 s" in str(batch[1])
    assert isinstance(batch[2], RunError)
    for i in (0, 3):
        assert_same_run(batch[i], simulate(comau, THETA0, traj, controllers[i], horizon, step))
    with pytest.raises(RunError, match=r"t = 0\.05 s"):
        simulate_many(comau, THETA0, traj, controllers[:2], horizon, step)


def test_batch_input_errors(comau):
    traj = PaperTrajectory()
    c = ProportionalController()
    with pytest.raises(InputError, match="one start per run"):
        simulate_many(comau, np.zeros((3, 6)), traj, [c, c], 0.1, 0.001)
    with pytest.raises(InputError, match="at least one controller"):
        simulate_many(comau, THETA0, traj, [], 0.1, 0.001)
    with pytest.raises(InputError, match="errors"):
        simulate_many(comau, THETA0, traj, [c], 0.1, 0.001, errors="ignore")
    with pytest.raises(InputError, match=r"q0\[1\]"):
        simulate_many(comau, np.array([THETA0, [np.nan] * 6]), traj, [c, c], 0.1, 0.001)
