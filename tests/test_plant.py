"""The dynamic plant against independent ground truth: energy, inverse dynamics, the kinematic
limit, torque limits, latency, noise seeds, and what it refuses."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import dqlqr
from dqlqr.errors import InputError
from dqlqr.plant import DynamicPlant, KinematicPlant, missing_inertia_links
from plant_loop import run_plant, table_metrics
from reference_motion import UR5_Q0, UR5_TARGET, ur5_motion

HORIZON, STEP = 1.0, 1e-3


@pytest.fixture(scope="module")
def ur5() -> dqlqr.Robot:
    return dqlqr.load_robot("ur5")


@pytest.fixture(scope="module")
def schedule() -> dqlqr.Schedule:
    weights = dqlqr.Weights(s=0.0, q=1.0, r=0.001)
    return dqlqr.plan(ur5_motion(), weights, horizon=HORIZON, step=STEP)


def controllers(schedule: dqlqr.Schedule) -> list[dqlqr.Controller]:
    return [
        dqlqr.LQRController(schedule),
        dqlqr.ProportionalController(10.0),
        dqlqr.FeedforwardController(10.0),
    ]


def energy(robot: dqlqr.Robot, q: np.ndarray, v: np.ndarray) -> float:
    data = robot.model.createData()
    kinetic = pin.computeKineticEnergy(robot.model, data, q, v)
    return float(kinetic + pin.computePotentialEnergy(robot.model, data, q))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_free_motion_conserves_energy_to_first_order(name: str) -> None:
    """Zero torque from rest for 1 s: the arm falls through metres of joint motion, and the
    energy (Pinocchio's kinetic + potential, not the integrator's) drifts by O(dt): at most
    1e-3 (UR5) / 5e-3 (Panda) of the peak kinetic energy at dt = 1e-4 s, halving with dt."""
    robot = dqlqr.load_robot(name)
    q0 = np.array(UR5_TARGET if name == "ur5" else (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8))
    drift = {}
    for dt in (1e-4, 5e-5):
        plant = DynamicPlant(step=dt, torque_limits=False)
        plant.start(robot, q0[None], 0.01, 100)
        e0, worst, peak = energy(robot, q0, np.zeros(robot.nv)), 0.0, 0.0
        for _ in range(100):
            plant.advance_with_torque(np.zeros(robot.nv), round(0.01 / dt))
            q, v = plant.true_state()
            worst = max(worst, abs(energy(robot, q[0], v[0]) - e0))
            peak = max(
                peak, pin.computeKineticEnergy(robot.model, robot.model.createData(), q[0], v[0])
            )
        assert np.max(np.abs(q[0] - q0)) > 2.0  # a large motion, not a rest
        drift[dt] = worst / peak
    assert drift[1e-4] <= (1e-3 if name == "ur5" else 5e-3)
    assert 1.8 < drift[1e-4] / drift[5e-5] < 2.2


@pytest.mark.parametrize("inner", ["computed_torque", "pd"])
def test_recorded_torque_satisfies_inverse_dynamics(ur5, schedule, inner: str) -> None:
    """``tau = M(q) qddot + nle(q, qdot)`` by ``pin.rnea`` at every recorded step, saturated
    or not."""
    plant = DynamicPlant(inner=inner, bandwidth=300.0)
    out = run_plant(
        ur5, np.array(UR5_Q0), ur5_motion(), [dqlqr.FeedforwardController(10.0)], 0.3, STEP, plant
    )
    data = ur5.model.createData()
    tau = np.array(
        [
            pin.rnea(ur5.model, data, q, v, a)
            for q, v, a in zip(out["q_true"][0], out["qdot_true"][0], out["qddot"][0], strict=True)
        ]
    )
    assert out["saturated"][0].any() and not out["saturated"][0].all()
    np.testing.assert_allclose(out["tau"][0], tau, rtol=0, atol=1e-8)


def test_stiff_inner_loop_tracks_like_the_kinematic_plant(ur5, schedule) -> None:
    """Bandwidth 2000 rad/s at a 0.05 ms plant step, no latency, no noise: Err. and Vel.
    within 1% of the kinematic plant's, for LQR, K and K+FF. Torque limits off: this loop asks
    10 kN m of the UR5 on the command's jump at t = 0 (with them on, LQR's Err. is 22% off)."""
    args = (ur5, np.array(UR5_Q0), ur5_motion())
    kin = run_plant(*args, controllers(schedule), HORIZON, STEP, KinematicPlant())
    plant = DynamicPlant(step=5e-5, bandwidth=2000.0, torque_limits=False)
    dyn = run_plant(*args, controllers(schedule), HORIZON, STEP, plant)
    for i in range(3):
        np.testing.assert_allclose(table_metrics(dyn, i), table_metrics(kin, i), rtol=0.01)
    # the helper loop on the kinematic plant is dqlqr.simulate
    for i, c in enumerate(controllers(schedule)):
        m = dqlqr.simulate(*args, c, HORIZON, STEP).meta["metrics"]
        np.testing.assert_allclose(table_metrics(kin, i), (m["error"], m["velocity"]), rtol=1e-12)


def test_torque_limits_are_never_exceeded_and_saturation_is_reported(ur5, schedule) -> None:
    args = (ur5, np.array(UR5_Q0), ur5_motion(), controllers(schedule)[1:], 0.2, STEP)
    effort = np.asarray(ur5.model.effortLimit)
    limited = run_plant(*args, DynamicPlant(bandwidth=1000.0))
    free = run_plant(*args, DynamicPlant(bandwidth=1000.0, torque_limits=False))
    assert np.all(limited["tau_peak"] <= effort) and np.all(np.abs(limited["tau"]) <= effort)
    assert np.any(free["tau_peak"] > effort)
    # saturated exactly where the unlimited loop would ask for more (the same first period)
    assert limited["saturated"][:, 0].all() and not limited["saturated"][:, -50:].any()
    assert np.any(np.isclose(limited["tau_peak"], effort, rtol=0, atol=1e-12))


def test_latency_applies_the_command_of_l_periods_ago(ur5) -> None:
    """Computed torque without saturation: ``qddot_k = bandwidth (qdot_cmd_{k-L} - qdot_k)``
    at each period's first sub-step, zero command before the first one arrives."""
    bw, lat = 150.0, 3
    plant = DynamicPlant(bandwidth=bw, latency=lat, torque_limits=False)
    out = run_plant(
        ur5, np.array(UR5_Q0), ur5_motion(), controllers(schedule)[1:2], 0.2, STEP, plant
    )
    cmd = np.vstack([np.zeros((lat, ur5.nv)), out["qdot"][0, :-lat]])
    np.testing.assert_allclose(
        out["qddot"][0, :-1], bw * (cmd - out["qdot_true"][0])[:-1], atol=1e-8
    )
    assert np.all(out["q_true"][0, : lat + 1] == out["q_true"][0, 0])  # at rest until then


def test_noise_seed_is_bit_for_bit(ur5) -> None:
    def run(seed: int, m: int = 1) -> dict:
        plant = DynamicPlant(noise=1e-3, seed=seed)
        cs = [dqlqr.ProportionalController(10.0) for _ in range(m)]
        return run_plant(ur5, np.array(UR5_Q0), ur5_motion(), cs, 0.2, STEP, plant)

    a, b, c = run(7), run(7), run(8)
    for name in ("e", "tau", "q", "q_true"):
        assert np.array_equal(a[name], b[name])
    assert not np.array_equal(a["q"], c["q"]) and not np.array_equal(a["tau"], c["tau"])
    noise = a["q"][0] - a["q_true"][0]
    assert abs(np.std(noise) - 1e-3) < 1e-4 and abs(np.mean(noise)) < 1e-4
    # a run alone equals the same run in a batch (one generator per run, the same seed)
    batch = run(7, m=2)
    assert np.array_equal(batch["tau"][1], a["tau"][0])


def test_robot_without_inertias_is_refused_naming_the_links() -> None:
    comau = dqlqr.load_robot("comau_smart_six")
    assert missing_inertia_links(comau) == [f"link_{i}" for i in range(1, 7)]
    with pytest.raises(InputError, match=r"comau_smart_six.*link_1, link_2, .*link_6 have none"):
        DynamicPlant().start(comau, np.zeros((1, 6)), STEP, 10)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"step": -1e-4}, "step"),
        ({"inner": "p"}, "inner"),
        ({"bandwidth": -1.0}, "bandwidth"),
        ({"bandwidth": 20000.0}, "bandwidth"),
        ({"latency": 1.5}, "latency"),
        ({"latency": -1}, "latency"),
        ({"noise": -0.1}, "noise"),
        ({"seed": 1.5}, "seed"),
        ({"torque_limits": "yes"}, "torque_limits"),
    ],
)
def test_bad_settings_name_the_key(kwargs: dict, key: str) -> None:
    with pytest.raises(InputError, match=rf"^{key}: "):
        DynamicPlant(**kwargs)


def test_plant_step_must_divide_the_control_step(ur5) -> None:
    with pytest.raises(InputError, match=r"^step: the plant step 0.0003 s does not divide"):
        DynamicPlant(step=3e-4).start(ur5, np.zeros((1, 6)), STEP, 10)
    with pytest.raises(InputError, match=r"^latency: 3 values for 2 runs"):
        DynamicPlant(latency=[0, 1, 2]).start(ur5, np.zeros((2, 6)), STEP, 10)
