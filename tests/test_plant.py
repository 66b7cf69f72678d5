"""The dynamic plant against independent ground truth: energy, inverse dynamics, the kinematic
limit, torque limits, latency, noise seeds, and what it refuses."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import dqlqr
from cli_runner import run_cli
from dqlqr.errors import InputError, ScenarioError
from dqlqr.loop import Trace
from dqlqr.loop.plant import DynamicPlant, KinematicPlant, missing_inertia_links
from dqlqr.scenario import load_scenario
from reference_motion import UR5_Q0, UR5_TARGET, ur5_motion

HORIZON, STEP = 1.0, 1e-3


def run_plant(
    robot: dqlqr.Robot,
    q0: np.ndarray,
    trajectory: dqlqr.Trajectory,
    controllers: list[dqlqr.Controller],
    horizon: float,
    step: float,
    plant: DynamicPlant | KinematicPlant,
) -> dict[str, np.ndarray]:
    """The batched loop's runs on ``plant``, their trace fields and records stacked (m, K, ...)."""
    traces = dqlqr.simulate_many(robot, q0, trajectory, controllers, horizon, step, plant=plant)
    out = {name: np.stack([getattr(tr, name) for tr in traces]) for name in ("e", "u", "qdot", "q")}
    out["t"] = traces[0].t
    for name in traces[0].records:
        out[name] = np.stack([tr.records[name] for tr in traces])
    out["metrics"] = [tr.meta["metrics"] for tr in traces]  # type: ignore[assignment]
    return out


def table_metrics(out: dict[str, np.ndarray], i: int = 0) -> tuple[float, float]:
    """Table I's Err. and Vel. of run ``i`` (Riemann sums over ``[0, t_f)``), from e and u."""
    tau = float(out["t"][1] - out["t"][0])
    err = float(np.sum(np.linalg.norm(out["e"][i, :-1], axis=1)) * tau)
    vel = float(np.sum(np.linalg.norm(out["u"][i, :-1], axis=1)) * tau)
    return err, vel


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


@pytest.mark.parametrize("inner", ["computed_torque", "pd"])
def test_a_zero_command_holds_the_arm_against_gravity(ur5, inner: str) -> None:
    """Both inner loops give ``tau = g(q)`` (Pinocchio's ``computeGeneralizedGravity``) at rest
    under a zero command, so the arm stays where it is."""
    plant = DynamicPlant(inner=inner)
    q0 = np.array([UR5_Q0, UR5_TARGET])
    plant.start(ur5, q0, STEP, 50)
    for _ in range(50):
        plant.apply(np.zeros((2, 6)), STEP)
    rec = plant.records()
    data = ur5.model.createData()
    g = np.array([pin.computeGeneralizedGravity(ur5.model, data, q) for q in q0])
    np.testing.assert_allclose(rec["tau"], np.broadcast_to(g[:, None], rec["tau"].shape), atol=1e-9)
    np.testing.assert_allclose(plant.true_state()[0], q0, rtol=0, atol=1e-12)
    assert np.all(rec["tau_variation"] < 1e-9) and not rec["saturated"].any()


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
        m = dyn["metrics"][i]
        np.testing.assert_allclose(table_metrics(dyn, i), (m["error"], m["velocity"]), rtol=1e-12)
        assert not (table_metrics(dyn, i) == table_metrics(kin, i))  # not the kinematic run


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
    # K (the controller this test used, from a list built around the fixture function
    # itself: LQRController now refuses what is not a Schedule)
    k = [dqlqr.ProportionalController(10.0)]
    out = run_plant(ur5, np.array(UR5_Q0), ur5_motion(), k, 0.2, STEP, plant)
    cmd = np.vstack([np.zeros((lat, ur5.nv)), out["qdot"][0, :-lat]])
    np.testing.assert_allclose(
        out["qddot"][0, :-1], bw * (cmd - out["qdot_true"][0])[:-1], atol=1e-8
    )
    assert np.all(out["q_true"][0, : lat + 1] == out["q_true"][0, 0])  # at rest until then


def test_per_run_settings_in_a_batch_are_each_run_alone(ur5) -> None:
    """One batch sweeps the plant's settings: run ``i`` is the run alone with its values."""
    args = (ur5, np.array(UR5_Q0), ur5_motion())
    ks = [dqlqr.ProportionalController(10.0) for _ in range(3)]
    plant = DynamicPlant(latency=[0, 3, 1], bandwidth=[150.0, 300.0, 200.0], noise=[0, 1e-3, 0])
    batch = dqlqr.simulate_many(*args, ks, 0.1, STEP, plant=plant)
    assert [tr.meta["plant"]["latency"] for tr in batch] == [0, 3, 1]
    own = DynamicPlant(latency=3, bandwidth=300.0, noise=1e-3)
    alone = dqlqr.simulate(*args, ks[1], 0.1, STEP, plant=own)
    assert alone.meta["plant"]["bandwidth"] == batch[1].meta["plant"]["bandwidth"] == 300.0
    # bit for bit in another batch; alone (a batch of one rounds differently) to 1e-6 N m
    pair = dqlqr.simulate_many(*args, ks[1:3], 0.1, STEP, plant=own)
    np.testing.assert_array_equal(batch[1].records["tau"], pair[0].records["tau"])
    np.testing.assert_allclose(batch[1].records["tau"], alone.records["tau"], rtol=0, atol=1e-6)
    assert not np.allclose(batch[0].records["tau"], batch[1].records["tau"])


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
    # a run alone is the same run in a batch (one generator per run, the same seed; the
    # batched loop's products may round differently)
    batch = run(7, m=2)
    np.testing.assert_allclose(batch["tau"][1], a["tau"][0], rtol=0, atol=1e-6)
    # the same draws: (q_true + n) - q_true is n to the rounding of q_true (1e-16 rad)
    np.testing.assert_allclose(batch["q"][1] - batch["q_true"][1], noise, rtol=0, atol=1e-15)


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


# ------------------------------------------------------------ [plant], the command line

UR5_TOML = (
    '[robot]\nname = "ur5"\nq0 = [{q0}]\n[time]\nhorizon = 0.2\nstep = 0.001\n'
    '[trajectory]\nkind = "paper"\ncenter = [0.0, 0.3, 0.5]\n[controller]\nkind = "k"\n'
).format(q0=", ".join(repr(x) for x in UR5_Q0))


def cli(args: list[str], cwd: Path) -> tuple[int, str, str]:
    return run_cli(args, cwd)


def test_plant_table_builds_the_dynamic_plant(tmp_path: Path) -> None:
    text = UR5_TOML + (
        '[plant]\nkind = "dynamic"\nstep = 0.0002\ninner = "pd"\nbandwidth = 150.0\n'
        "torque_limits = false\nlatency = 2\nnoise = 0.001\nseed = 5\n"
    )
    (tmp_path / "s.toml").write_text(text)
    scn = load_scenario(tmp_path / "s.toml")
    assert isinstance(scn.plant, DynamicPlant)
    d = scn.plant.describe()
    assert (d["step"], d["inner"], d["bandwidth"], d["torque_limits"]) == (2e-4, "pd", 150.0, False)
    assert (d["latency"], d["noise"], d["seed"]) == (2, 0.001, 5)
    assert load_scenario("paper").plant is None
    over = scn.with_overrides(plant_options={"latency": 0, "bandwidth": 300.0})
    assert over.plant is not None and over.plant.describe()["latency"] == 0
    assert over.plant.describe()["bandwidth"] == 300.0 and over.plant.describe()["seed"] == 5
    assert scn.with_overrides(plant="kinematic").plant is None


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("step = 0.0003", r"\[plant\] step: the plant step 0.0003 s does not divide the control"),
        ("step = 0", r"\[plant\] step: expected a plant step in seconds > 0, got 0"),
        ("bandwidth = -5.0", r"\[plant\] bandwidth: expected a bandwidth >= 0 in rad/s, got -5.0"),
        ("bandwidth = 50000.0", r"\[plant\] bandwidth: 50000 rad/s is too fast for the plant step"),
        ("latency = 1.5", r"\[plant\] latency: expected a whole number >= 0 \(control periods\)"),
        ("latency = -1", r"\[plant\] latency: expected a whole number"),
        ("noise = -0.1", r"\[plant\] noise: expected a standard deviation >= 0 in rad, got -0.1"),
        ('seed = "a"', r"\[plant\] seed: expected a whole number >= 0 \(a seed\)"),
        ("seed = -1", r"\[plant\] seed: expected a whole number >= 0 \(a seed\)"),
        ('inner = "pid"', r'\[plant\] inner: expected one of "computed_torque", "pd", got "pid"'),
        ("torque_limits = 1", r"\[plant\] torque_limits: expected true or false, got 1"),
        ("bandwith = 100.0", r'\[plant\] bandwith: unknown key, .*did you mean "bandwidth"\?'),
        ('kind = "dynamc"', r'\[plant\] kind: expected one of "kinematic", "dynamic"'),
    ],
)
def test_bad_plant_values_exit_2_naming_the_key_before_any_run(
    tmp_path: Path, table: str, message: str
) -> None:
    kind = "" if table.startswith("kind") else 'kind = "dynamic"\n'
    (tmp_path / "s.toml").write_text(UR5_TOML + f"[plant]\n{kind}{table}\n")
    with pytest.raises(ScenarioError, match=rf"^{tmp_path / 's.toml'}: {message}"):
        load_scenario(tmp_path / "s.toml")
    if table.split()[0] not in ("step", "bandwidth", "latency", "bandwith"):
        return  # the command line goes through load_scenario: run it for the four
    code, out, err = cli(["simulate", "s.toml", "--out", "t.npz"], tmp_path)
    assert code == 2 and out == "" and re.search(message, err) and len(err.splitlines()) == 1
    assert not (tmp_path / "t.npz").exists()


def test_kinematic_plant_takes_no_dynamic_keys_and_comau_is_refused(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(UR5_TOML + "[plant]\nlatency = 1\n")
    with pytest.raises(ScenarioError, match=r'\[plant\] latency: only used with kind = "dynamic"'):
        load_scenario(tmp_path / "s.toml")
    code, _, err = cli(["simulate", "--plant", "dynamic"], tmp_path)
    assert code == 2 and "--plant: robot 'comau_smart_six'" in err and "link_6 have none" in err
    (tmp_path / "c.toml").write_text('[robot]\nname = "comau_smart_six"\n[plant]\nkind = "dynamic"')
    with pytest.raises(ScenarioError, match=r"\[plant\] kind: robot 'comau_smart_six'.*link_1"):
        load_scenario(tmp_path / "c.toml")
    (tmp_path / "s.toml").write_text(UR5_TOML)
    code, _, err = cli(["simulate", "s.toml", "--noise", "0.01"], tmp_path)
    assert code == 2 and err.startswith("dqlqr: error: --noise: only used with the dynamic plant")
    for args, message in [
        (["--plant", "dynamic", "--plant-step", "0.0003"], "--plant-step: the plant step 0.0003"),
        # the control step typed, the plant step the default: --step is at fault (issue 29)
        (["--plant", "dynamic", "--step", "0.00025"], "--step: the plant step 0.0001 s"),
        (["--plant", "dynamic", "--bandwidth", "-1"], "--bandwidth: expected a bandwidth >= 0"),
        (["--plant", "dynamic", "--latency", "-2"], "--latency: expected a whole number"),
        (["--plant", "dynamo"], "--plant: expected one of kinematic, dynamic"),
    ]:
        code, out, err = cli(["simulate", "s.toml", "--horizon", "0.1", *args], tmp_path)
        assert code == 2 and out == "" and message in err, (args, err)


def test_simulate_json_trace_and_csv_of_a_dynamic_run(tmp_path: Path) -> None:
    """The CLI's dynamic run: its metrics from its own records (recomputed here), ``tau`` kept
    in the saved trace and CSV, and the same run as the plant driven directly."""
    (tmp_path / "s.toml").write_text(UR5_TOML)
    args = ["simulate", "s.toml", "--plant", "dynamic", "--latency", "1", "--json"]
    code, out, err = cli([*args, "--out", "t.npz", "--csv", "t.csv"], tmp_path)
    assert code == 0, err
    result = json.loads(out)
    m, plant = result["metrics"], result["plant"]
    assert plant["kind"] == "dynamic" and plant["latency"] == 1 and plant["effort"][0] == 150.0
    trace = Trace.load(tmp_path / "t.npz")
    tau, effort = trace.records["tau"], np.array(plant["effort"])
    assert tau.shape == (201, 6) and trace.records["saturated"].dtype == bool
    assert m["torque"] == pytest.approx(np.sum(np.linalg.norm(tau[:-1], axis=1)) * 1e-3)
    assert m["peak_torque_ratio"] == pytest.approx(np.max(trace.records["tau_peak"][:-1] / effort))
    assert m["peak_torque_ratio"] <= 1.0
    assert m["saturated_fraction"] == pytest.approx(np.mean(trace.records["saturated"][:-1]))
    # the variation over sub-steps bounds the one sampled at the control rate (and g(q0) first)
    g0 = pin.computeGeneralizedGravity(
        dqlqr.load_robot("ur5").model, dqlqr.load_robot("ur5").model.createData(), np.array(UR5_Q0)
    )
    sampled = np.vstack([g0, tau[:-1]])
    assert m["torque_variation"] >= np.sum(np.linalg.norm(np.diff(sampled, axis=0), axis=1))
    csv = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(csv[:, -6:], tau)
    assert Trace.load(tmp_path / "t.npz").meta["metrics"] == m
    # the same run, straight through the plant
    scn = load_scenario(tmp_path / "s.toml")
    direct = run_plant(
        scn.robot, scn.q0, scn.trajectory, [scn.controller()], 0.2, 1e-3, DynamicPlant(latency=1)
    )
    np.testing.assert_array_equal(direct["tau"][0], tau)
    assert direct["metrics"][0] == m
    assert m["error"] == pytest.approx(table_metrics(direct)[0], rel=1e-12)
