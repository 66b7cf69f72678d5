"""Closed loops side by side: the same traces as one ``simulate`` per controller (#6)."""

from __future__ import annotations

import numpy as np
import pytest

from dqlqr import paper
from dqlqr.control import FeedforwardController, ProportionalController, Pseudoinverse
from dqlqr.lockstep import runs_in_lockstep, simulate_lockstep
from dqlqr.simulate import Trace, simulate
from dqlqr.trajectory import FunctionTrajectory, PaperTrajectory

FIELDS = ("q", "qdot", "h", "h_d", "e", "u", "sigma_min")


def _assert_same(a: Trace, b: Trace) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * max(1.0, np.abs(y).max()))
    for key, value in b.meta["metrics"].items():
        assert a.meta["metrics"][key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
    assert {k: v for k, v in a.meta.items() if k != "metrics"} == {
        k: v for k, v in b.meta.items() if k != "metrics"
    }
    np.testing.assert_array_equal(a.limit_flags, b.limit_flags)


def test_paper_runs_in_lockstep_equal_the_sequential_ones(comau, paper_traces):
    """``paper.run`` (lockstep) against ``simulate`` one case at a time, to 1e-12."""
    controllers = paper.controllers_for(paper.CASES)
    assert runs_in_lockstep(comau, controllers)
    for case, controller in zip(paper.CASES, controllers, strict=True):
        one = simulate(
            comau, paper.THETA0, PaperTrajectory(), controller, paper.HORIZON, paper.STEP
        )
        _assert_same(paper_traces[case], one)


def test_mixed_and_reordered_controllers_near_a_singularity(comau):
    """K+FF with h_d, K, a damped pseudo-inverse that engages (the SVD steps), in any order."""
    q0 = np.array([0.0, 0.3, -1.2, 0.0, 0.05, 0.0])  # wrist nearly straight: N nearly singular
    controllers = [
        FeedforwardController(5.0, feedforward="desired", pinv=Pseudoinverse(threshold=0.2)),
        ProportionalController(3.0),
        FeedforwardController(8.0, pinv=Pseudoinverse(threshold=0.2)),
    ]
    lock = simulate_lockstep(comau, q0, PaperTrajectory(), controllers, 0.5, 0.001)
    for controller, trace in zip(controllers, lock, strict=True):
        one = simulate(comau, q0, PaperTrajectory(), controller, 0.5, 0.001)
        assert np.min(one.sigma_min) < 0.2 * 1.01  # the SVD path ran
        _assert_same(trace, one)


def test_reference_on_the_far_side_is_negated_as_simulate_does(comau):
    paper_ref = PaperTrajectory()
    far = FunctionTrajectory(lambda t: -paper_ref.sample(t)[0], lambda t: -paper_ref.sample(t)[1])
    q0 = np.array([0.1, 0.2, -1.4, 0.1, 1.3, 0.2])
    controllers = [ProportionalController(10.0), FeedforwardController(10.0)]
    lock = simulate_lockstep(comau, q0, far, controllers, 0.2, 0.001)
    near = simulate_lockstep(comau, q0, paper_ref, controllers, 0.2, 0.001)
    assert lock[0].meta["reference_sign"] == -near[0].meta["reference_sign"]
    for controller, trace in zip(controllers, lock, strict=True):
        _assert_same(trace, simulate(comau, q0, far, controller, 0.2, 0.001))


def test_other_controllers_run_one_after_the_other(comau):
    class Halved(ProportionalController):
        def task_command(self, k, e, h, h_d, dh_d):
            return 0.5 * super().task_command(k, e, h, h_d, dh_d)

    controllers = [Halved(10.0), ProportionalController(10.0)]
    assert not runs_in_lockstep(comau, controllers)
    a, b = simulate_lockstep(comau, paper.THETA0, PaperTrajectory(), controllers, 0.2, 0.001)
    _assert_same(a, simulate(comau, paper.THETA0, PaperTrajectory(), controllers[0], 0.2, 0.001))
    np.testing.assert_allclose(a.u, 0.5 * -10.0 * a.e, atol=1e-15)
    assert b.meta["controller"]["k"] == 10.0


def test_a_seven_joint_arm_in_lockstep():
    """N^T N is singular by construction for 7 joints: every step takes the SVD path."""
    from dqlqr.robot import load_robot

    panda = load_robot("panda")
    q0 = panda.random_configuration(3)
    controllers = [ProportionalController(2.0), FeedforwardController(2.0)]
    lock = simulate_lockstep(panda, q0, PaperTrajectory(), controllers, 0.1, 0.001)
    for controller, trace in zip(controllers, lock, strict=True):
        _assert_same(trace, simulate(panda, q0, PaperTrajectory(), controller, 0.1, 0.001))
