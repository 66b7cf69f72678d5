"""The known-bias claim: a drifting base, planned for (modelled) or not.

The arm's base turns at 0.2 rad/s about the vertical and translates at 5 cm/s, so the tool
pose is ``h_b(t) FK(q)``. The three error integrals (no drift / drift not modelled / drift
modelled in the plan) are printed in the README; this test is their source.
"""

from __future__ import annotations

import numpy as np
import pytest

from dqlqr import dualquat as dq
from dqlqr.control import LQRController
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import InputError
from dqlqr.loop import simulate
from dqlqr.paper import HORIZON, STEP_1MS, THETA0
from dqlqr.planner import plan
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights

#: The drift study (README) runs on the first reading's 1 ms grid.
STEP = STEP_1MS

DRIFT = BaseDrift(linear=[0.04, -0.03, 0.0], angular=[0.0, 0.0, 0.2])


def test_base_pose_and_twist_agree():
    """dh_b/dt = (1/2) xi_b h_b, checked by central differences."""
    t = np.linspace(0.0, 3.0, 31)
    eps = 1e-6
    dh = (DRIFT.pose(t + eps) - DRIFT.pose(t - eps)) / (2 * eps)
    np.testing.assert_allclose(dh, 0.5 * dq.mul(DRIFT.twist(t), DRIFT.pose(t)), atol=1e-8)
    np.testing.assert_allclose(dq.translation(DRIFT.pose(2.0)), [0.08, -0.06, 0.0], atol=1e-15)


def test_error_terms_are_exact(comau):
    """de/dt of the drifting arm equals (A + dA) e + u + c + dc at any state, not just e = 0."""
    from dqlqr.planner import error_dynamics

    traj = PaperTrajectory()
    rng = np.random.default_rng(1)
    for _ in range(5):
        t = float(rng.uniform(0, 3))
        q = comau.random_configuration(rng)
        qdot = rng.normal(size=6)
        h_d, dh_d = traj.sample(t)

        def e_of(s, q=q, qdot=qdot, t=t):
            h = dq.mul(DRIFT.pose(t + s), comau.pose(q + s * qdot))
            return dq.error(h, traj.sample(t + s)[0])

        eps = 1e-6
        de = (e_of(eps) - e_of(-eps)) / (2 * eps)
        A, c = error_dynamics(h_d[None], dh_d[None])
        dA, dc = DRIFT.error_terms(np.array([t]), h_d[None])
        h_b = DRIFT.pose(t)
        h, J = comau.pose_and_jacobian(q)
        h = dq.mul(h_b, h)
        J = dq.hplus(h_b) @ J
        u = -dq.hminus(h_d) @ dq.C8 @ J @ qdot
        e = dq.error(h, h_d)
        np.testing.assert_allclose(de, (A[0] + dA[0]) @ e + u + c[0] + dc[0], atol=1e-7)


@pytest.fixture(scope="module")
def drift_runs(comau):
    traj = PaperTrajectory()
    weights = Weights.paper(r=0.001)
    plain = plan(traj, weights, HORIZON, STEP)
    modelled = plan(traj, weights, HORIZON, STEP, disturbance=DRIFT)
    runs = {
        "no drift": simulate(comau, THETA0, traj, LQRController(plain), HORIZON, STEP),
        "drift, not modelled": simulate(
            comau, THETA0, traj, LQRController(plain), HORIZON, STEP, disturbance=DRIFT
        ),
        "drift, modelled": simulate(
            comau, THETA0, traj, LQRController(modelled), HORIZON, STEP, disturbance=DRIFT
        ),
    }
    return runs


def tracking_error(trace):
    """Integral of ||e|| over the tracking phase [1, 2.5] s: after the q ramp, before the
    S = 0 end effect (with S = 0 the gain falls to zero at t_f and every run drifts off)."""
    sel = (trace.t >= 1.0) & (trace.t < 2.5)
    return float(np.sum(np.linalg.norm(trace.e[sel], axis=1)) * trace.step)


def position_error_mm(trace):
    sel = (trace.t >= 1.0) & (trace.t < 2.5)
    return 1000 * float(
        np.mean(np.linalg.norm(trace.translation[sel] - trace.translation_d[sel], axis=1))
    )


def test_modelled_drift_tracks_like_no_drift_and_unmodelled_does_not(drift_runs):
    none, unmod, mod = (
        drift_runs[k] for k in ("no drift", "drift, not modelled", "drift, modelled")
    )
    # tracking phase: modelled no worse than no drift (+5%); not modelled at least 25% worse
    assert tracking_error(mod) < 1.05 * tracking_error(none)
    assert tracking_error(unmod) > 1.25 * tracking_error(none)
    # the tool position error tells the same story, in millimetres
    assert position_error_mm(mod) < 1.1 * position_error_mm(none)
    assert position_error_mm(unmod) > 2.0 * position_error_mm(none)
    # and over the whole run (the README's three error integrals)
    total = {k: tr.meta["metrics"]["error"] for k, tr in drift_runs.items()}
    assert abs(total["drift, modelled"] - total["no drift"]) < 0.5 * abs(
        total["drift, not modelled"] - total["no drift"]
    )


def test_bad_drift():
    with pytest.raises(InputError, match=r"disturbance\.linear"):
        BaseDrift(linear=[0.0, 0.0])
    with pytest.raises(InputError, match=r"disturbance\.angular"):
        BaseDrift(angular=[0.0, float("nan"), 0.0])


if __name__ == "__main__":  # print the README's table: python tests/test_disturbance.py
    from dqlqr.robot import load_robot

    runs = drift_runs.__wrapped__(load_robot("comau_smart_six"))  # type: ignore[attr-defined]
    print("| run | error integral, [0, 3] s | [1, 2.5] s | mean position error, [1, 2.5] s |")
    print("|---|---|---|---|")
    for name, tr in runs.items():
        print(
            f"| {name} | {tr.meta['metrics']['error']:.4f} | {tracking_error(tr):.5f} | "
            f"{position_error_mm(tr):.2f} mm |"
        )
