"""The mujoco plant against the dynamic plant (a second engine), Pinocchio's kinematics, and
what it refuses: the two engines must give one answer where both model the same arm."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

import dqlqr
from cli_runner import run_cli
from dqlqr import dualquat as dq
from dqlqr.constraints import Plane
from dqlqr.errors import InputError
from dqlqr.loop.mujoco import INTEGRATORS, MujocoPlant, build_model, tool_placement
from dqlqr.loop.plant import DynamicPlant
from dqlqr.scenario import load_scenario
from reference_motion import UR5_Q0, UR5_TARGET, wobble

STEP = 1e-3
PANDA_TARGET = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8)
START_OFFSET = 0.05  # rad in every joint: the controller has an error to correct


@pytest.fixture(scope="module", params=["ur5", "panda"])
def arm(request: pytest.FixtureRequest) -> tuple[dqlqr.Robot, np.ndarray, Any, dqlqr.Schedule]:
    """A robot, its start, a wobble about its target pose and the LQR schedule of it."""
    name = request.param
    robot = dqlqr.load_robot(name)
    target = np.array(UR5_TARGET if name == "ur5" else PANDA_TARGET)
    h = robot.pose(target)
    motion = wobble(h[:4], dq.translation(h), radius=0.05, swing=0.2)
    q0 = np.array(UR5_Q0) if name == "ur5" else target + START_OFFSET
    schedule = dqlqr.plan(motion, dqlqr.Weights(s=0.0, q=1.0, r=0.001), horizon=0.5, step=STEP)
    return robot, q0, motion, schedule


def run(arm: tuple[Any, ...], plant: DynamicPlant, horizon: float = 0.5) -> dqlqr.Trace:
    robot, q0, motion, schedule = arm
    ctrl = dqlqr.LQRController(schedule)
    return dqlqr.simulate(robot, q0, motion, ctrl, horizon=horizon, step=STEP, plant=plant)


def rms_torque(trace: dqlqr.Trace) -> float:
    tau = trace.records["tau"][:-1]
    return float(np.sqrt(np.mean(np.sum(tau * tau, axis=1))))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_tool_frame_and_every_link_agree_with_pinocchio(name: str) -> None:
    """MuJoCo's body of each URDF link against Pinocchio's frame of the same name, at 50
    random configurations: positions and rotations within 1e-9 (the tool frame among them)."""
    import pinocchio as pin

    robot = dqlqr.load_robot(name)
    model = build_model(robot, step=1e-4)
    data = mujoco.MjData(model)
    pdata = robot.model.createData()
    links = [model.body(b).name for b in range(1, model.nbody)]
    assert robot.frame in links
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(50):
        q = robot.random_configuration(rng)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pin.framesForwardKinematics(robot.model, pdata, q)
        for b, link in enumerate(links, start=1):
            oMf = pdata.oMf[robot.model.getFrameId(link)]
            worst = max(
                worst,
                float(np.max(np.abs(data.xpos[b] - oMf.translation))),
                float(np.max(np.abs(data.xmat[b].reshape(3, 3) - oMf.rotation))),
            )
        p, R = tool_placement(model, q, robot.frame)
        tool = robot.placement(q)
        np.testing.assert_allclose(p, tool.translation, rtol=0, atol=1e-9)
        np.testing.assert_allclose(R, tool.rotation, rtol=0, atol=1e-9)
    assert worst < 1e-9


def test_model_keeps_the_urdf_inertias_damping_and_efforts() -> None:
    """Masses, joint damping (the Panda's URDF has 0.003 N m s/rad) and effort limits as
    Pinocchio read them from the same file: nothing invented, nothing dropped."""
    for name in ("ur5", "panda"):
        robot = dqlqr.load_robot(name)
        model = build_model(robot, step=1e-4)
        total = sum(float(robot.model.inertias[j].mass) for j in range(robot.model.njoints))
        assert model.body_mass.sum() == pytest.approx(total, rel=1e-12)
        np.testing.assert_allclose(model.dof_damping, robot.model.damping, rtol=0, atol=0)
        np.testing.assert_allclose(model.jnt_actfrcrange[:, 1], robot.model.effortLimit)
        assert model.opt.timestep == 1e-4 and model.nu == 0


def test_urdf_damping_and_friction_become_mujocos(tmp_path: Path) -> None:
    """``<dynamics damping="0.7" friction="0.4"/>`` on the UR5's first joint: MuJoCo's joint
    damping and friction loss, as Pinocchio reads them."""
    ur5 = dqlqr.load_robot("ur5")
    text = Path(ur5.urdf_path).read_text()  # type: ignore[arg-type]
    old = '<dynamics damping="0.0" friction="0.0"/>'
    new = '<dynamics damping="0.7" friction="0.4"/>'
    (tmp_path / "ur5.urdf").write_text(text.replace(old, new, 1))
    robot = dqlqr.load_robot(
        urdf=tmp_path / "ur5.urdf", frame="tool0", package_dirs=list(ur5.package_dirs)
    )
    model = build_model(robot, step=1e-4)
    np.testing.assert_array_equal(model.dof_damping, [0.7, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(model.dof_frictionloss, [0.4, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(model.dof_damping, robot.model.damping)
    np.testing.assert_array_equal(model.dof_frictionloss, robot.model.friction)


@pytest.mark.parametrize("inner", ["computed_torque", "pd"])
def test_two_engines_one_answer(arm, inner: str) -> None:
    """The same closed loop (LQR, 0.5 s, 1 ms control, 0.1 ms plant step, torque limits on) on
    the dynamic plant and on MuJoCo, no contacts: Err. and Vel. within 1%, RMS torque within
    2% (they agree far closer: see docs/howto/mujoco.md)."""
    dyn = run(arm, DynamicPlant(inner=inner))
    muj = run(arm, MujocoPlant(inner=inner))
    assert muj.meta["plant"]["contacts"] == {
        "count": 0,
        "first_time": None,
        "max_penetration": 0.0,
    }
    for key in ("error", "velocity"):
        assert muj.meta["metrics"][key] == pytest.approx(dyn.meta["metrics"][key], rel=0.01)
    assert rms_torque(muj) == pytest.approx(rms_torque(dyn), rel=0.02)
    assert rms_torque(muj) > 1.0  # the arm is held against gravity, not at rest


@pytest.mark.parametrize("gravity_torque", [False, True])
def test_the_engine_applies_no_force_of_its_own(gravity_torque: bool) -> None:
    """With the PD loop's gravity computed (``gravity_torque``) or not, MuJoCo applies no force
    but ``qfrc_applied``: at rest with none, its acceleration is Pinocchio's ABA under zero
    torque (1e-9), and ``qfrc_gravcomp`` is Pinocchio's ``g(q)``. MuJoCo 4.2 added the gravity
    routed to actuators into ``qfrc_actuator`` with no actuator at all: the arm hung still and the
    PD loop compensated gravity twice, until actuation was switched off in the model."""
    import pinocchio as pin

    robot = dqlqr.load_robot("ur5")
    q = np.array(UR5_TARGET)
    model = build_model(robot, step=1e-4, gravity_torque=gravity_torque, contacts=False)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    pdata = robot.model.createData()
    free_fall = pin.aba(robot.model, pdata, q, np.zeros(6), np.zeros(6))
    assert np.max(np.abs(free_fall)) > 1.0
    np.testing.assert_allclose(data.qacc, free_fall, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data.qfrc_actuator, 0.0, rtol=0, atol=0)
    if gravity_torque:
        gravity = pin.computeGeneralizedGravity(robot.model, pdata, q)
        np.testing.assert_allclose(-data.qfrc_gravcomp, -gravity, rtol=0, atol=1e-9)


def test_latency_noise_and_seed_are_the_dynamic_plants(arm) -> None:
    """Two runs in one batch with latency 2 and noise 1e-3 rad (seeds 3 and 4): each run's
    measured joints on MuJoCo within 1e-6 rad of the dynamic plant's (1e-4 on the Panda,
    whose URDF damping only MuJoCo applies), and the two seeds' noise different (the FIFO and
    the generators are the dynamic plant's)."""
    robot, q0, motion, schedule = arm
    settings: dict[str, Any] = {"latency": 2, "noise": 1e-3, "seed": [3, 4]}
    ctrls = [dqlqr.LQRController(schedule), dqlqr.LQRController(schedule)]
    out = {}
    for plant in (DynamicPlant(**settings), MujocoPlant(**settings)):
        traces = dqlqr.simulate_many(robot, q0, motion, ctrls, 0.5, STEP, plant=plant)
        out[plant.kind] = np.stack([tr.q for tr in traces])
    atol = 1e-6 if robot.name == "ur5" else 1e-4
    np.testing.assert_allclose(out["mujoco"], out["dynamic"], rtol=0, atol=atol)
    assert np.max(np.abs(out["mujoco"][0] - out["mujoco"][1])) > 1e-4


def test_falling_ur5_with_zero_torque() -> None:
    """Zero torque from rest for 0.5 s at a 0.05 ms step, MuJoCo's contacts off: the UR5's
    joint angles within 1e-3 rad of the dynamic plant's (in fact 1e-9: the same semi-implicit
    Euler on the same rigid bodies; the arm falls through more than 1 rad). With contacts on,
    the falling arm folds into itself: MuJoCo reports it, and the engines part."""
    robot = dqlqr.load_robot("ur5")
    q0 = np.array(UR5_TARGET)[None]
    final = {}
    for plant in (DynamicPlant(step=5e-5), MujocoPlant(step=5e-5, contacts=False)):
        plant.start(robot, q0, 0.01, 50)
        plant.advance_with_torque(np.zeros(robot.nv), 10_000)
        final[plant.kind] = plant.true_state()[0][0]
    assert np.max(np.abs(final["dynamic"] - q0[0])) > 1.0
    assert np.max(np.abs(final["mujoco"] - final["dynamic"])) < 1e-9
    touching = MujocoPlant(step=5e-5)
    touching.start(robot, q0, 0.01, 50)
    touching.advance_with_torque(np.zeros(robot.nv), 10_000)
    assert touching.describe(run=0)["contact_pairs"]
    assert np.max(np.abs(touching.true_state()[0][0] - final["dynamic"])) > 0.1


def test_falling_panda_with_its_urdf_damping() -> None:
    """The Panda's URDF gives every joint a damping of 0.003 N m s/rad: MuJoCo applies it, the
    dynamic plant does not (they are 0.05 rad apart after a 0.5 s fall, 1e-14 with MuJoCo's
    damping zeroed). That gap is the damping's effect: SciPy's DOP853 on Pinocchio's ABA
    (an independent integrator) with ``tau = -D v`` against ``tau = 0`` gives it within 5%."""
    import pinocchio as pin
    from scipy.integrate import solve_ivp

    robot = dqlqr.load_robot("panda")
    q0 = np.array(PANDA_TARGET)
    data, damping = robot.model.createData(), np.asarray(robot.model.damping)
    assert np.all(damping == 0.003)

    def fall(d: np.ndarray) -> np.ndarray:
        def rhs(_t: float, x: np.ndarray) -> np.ndarray:
            v = x[7:]
            return np.concatenate([v, pin.aba(robot.model, data, x[:7], v, -d * v)])

        x0 = np.concatenate([q0, np.zeros(7)])
        return solve_ivp(rhs, (0.0, 0.5), x0, "DOP853", rtol=1e-11, atol=1e-12).y[:7, -1]

    final = {}
    for plant in (DynamicPlant(step=5e-5), MujocoPlant(step=5e-5, contacts=False)):
        plant.start(robot, q0[None], 0.01, 50)
        plant.advance_with_torque(np.zeros(7), 10_000)
        final[plant.kind] = plant.true_state()[0][0]
    assert np.max(np.abs(final["dynamic"] - q0)) > 1.0
    effect = fall(damping) - fall(np.zeros(7))
    gap = final["mujoco"] - final["dynamic"]
    assert np.max(np.abs(effect)) > 0.01
    assert np.linalg.norm(gap - effect) < 0.05 * np.linalg.norm(effect)


def test_integrators_are_selectable_and_converge() -> None:
    """The UR5 falling 0.2 s (contacts off): each of MuJoCo's integrators at 0.1 ms within
    1e-3 rad of SciPy's DOP853 on Pinocchio's ABA (rtol 1e-11, an independent integrator);
    rk4 at least 10x closer than euler (4th order against 1st)."""
    import pinocchio as pin
    from scipy.integrate import solve_ivp

    robot = dqlqr.load_robot("ur5")
    q0 = np.array(UR5_TARGET)
    data = robot.model.createData()
    zero = np.zeros(6)

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[6:], pin.aba(robot.model, data, x[:6], x[6:], zero)])

    exact = solve_ivp(rhs, (0.0, 0.2), np.concatenate([q0, zero]), "DOP853", rtol=1e-11,
                      atol=1e-12).y[:6, -1]  # fmt: skip
    gaps = {}
    for integrator in INTEGRATORS:
        plant = MujocoPlant(step=1e-4, integrator=integrator, contacts=False)
        plant.start(robot, q0[None], 0.01, 20)
        plant.advance_with_torque(zero, 2_000)
        gaps[integrator] = float(np.max(np.abs(plant.true_state()[0][0] - exact)))
        assert plant.describe()["integrator"] == f"MuJoCo {integrator}"
    assert all(g < 1e-3 for g in gaps.values()), gaps
    assert gaps["rk4"] < 0.1 * gaps["euler"], gaps


def test_torque_limits_clip_and_saturation_is_reported(arm) -> None:
    """A stiff loop (bandwidth 400) saturates: the recorded torques never exceed the URDF's
    effort, and the periods counted saturated are the dynamic plant's."""
    robot = arm[0]
    traces = {}
    for plant in (DynamicPlant(bandwidth=400.0), MujocoPlant(bandwidth=400.0)):
        traces[plant.kind] = run(arm, plant)
    rec = traces["mujoco"].records
    effort = np.asarray(robot.model.effortLimit)
    assert np.all(np.abs(rec["tau_peak"]) <= effort + 1e-12)
    assert rec["saturated"].any()
    np.testing.assert_array_equal(rec["saturated"], traces["dynamic"].records["saturated"])


def test_a_plane_through_the_arm_makes_contacts_and_self_collisions_count() -> None:
    """A wall 10 cm ahead of the UR5's tool (a plane, its normal towards the arm), the tool
    commanded into it at 0.2 m/s: contacts reported (count, first time, penetration), the
    wall in every pair; none before 0.1 s. And a folded
    configuration where the wrist lies on the upper arm (non-adjacent links) makes contacts
    with no obstacle at all."""
    robot = dqlqr.load_robot("ur5")
    q0 = np.array(UR5_TARGET)
    x = float(robot.placement(q0).translation[0])
    wall = Plane(name="wall", point=[x + 0.1, 0.0, 0.0], normal=[-1.0, 0.0, 0.0])
    plant = MujocoPlant(obstacles=[wall])
    n = 800
    plant.start(robot, q0[None], STEP, n)
    for _ in range(n):
        q = plant.measured()[0]
        ahead = np.linalg.pinv(_translation_jacobian(robot, q)) @ np.array([0.2, 0.0, 0.0])
        plant.apply(ahead[None], STEP)
    rec = plant.records()
    d = plant.describe(run=0)
    assert d["contacts"]["count"] > 0 and rec["contacts"][0].sum() > 0
    # the wrist's links reach further than the tool frame's origin: first contact before the
    # origin's 0.5 s, but not at once
    assert 0.1 < d["contacts"]["first_time"] <= 0.5
    assert 0.0 < d["contacts"]["max_penetration"] < 0.05
    assert all(pair.startswith("wall/") or pair.endswith("/wall") for pair in d["contact_pairs"])

    folded = MujocoPlant()
    q_fold = np.array([0.0, -0.3, 2.9, 0.0, 0.0, 0.0])
    folded.start(robot, q_fold[None], STEP, 2)
    for _ in range(2):
        folded.apply(np.zeros((1, 6)), STEP)
    pairs = folded.describe(run=0)["contact_pairs"]
    assert folded.describe(run=0)["contacts"]["count"] > 0, pairs
    adjacent = {("base_link", "shoulder_link"), ("shoulder_link", "upper_arm_link")}
    adjacent |= {("upper_arm_link", "forearm_link"), ("forearm_link", "wrist_1_link")}
    for pair in pairs:
        a, b = pair.split("/")
        assert (a, b) not in adjacent and (b, a) not in adjacent, pair
    # a second collision checker (hpp-fcl through Pinocchio, on the meshes themselves, where
    # MuJoCo collides their convex hulls) finds the upper arm and the wrist 2 interpenetrating
    assert "upper_arm_link/wrist_2_link" in pairs
    assert _fcl_collides(robot, q_fold, "upper_arm_link", "wrist_2_link")
    assert not _fcl_collides(robot, q0, "upper_arm_link", "wrist_2_link")


def _fcl_collides(robot: dqlqr.Robot, q: np.ndarray, a: str, b: str) -> bool:
    import pinocchio as pin

    geoms = pin.GeometryModel(robot.collision_model)
    geoms.removeAllCollisionPairs()
    names = [g.name for g in geoms.geometryObjects]
    geoms.addCollisionPair(pin.CollisionPair(names.index(f"{a}_0"), names.index(f"{b}_0")))
    data = geoms.createData()
    pin.computeCollisions(robot.model, robot.model.createData(), geoms, data, q, True)
    return bool(data.collisionResults[0].isCollision())


def _translation_jacobian(robot: dqlqr.Robot, q: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    data = robot.model.createData()
    J = pin.computeFrameJacobian(
        robot.model, data, q, robot.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )
    return np.asarray(J[:3])


def test_bad_integrator_names_the_key() -> None:
    with pytest.raises(InputError, match=r"^integrator: expected one of euler, implicitfast"):
        MujocoPlant(integrator="rk5")


# ---------------------------------------------------------------------- scenario and CLI

UR5_TOML = (
    '[robot]\nname = "ur5"\nq0 = [{q0}]\n[time]\nhorizon = 0.2\nstep = 0.001\n'
    '[trajectory]\nkind = "paper"\ncenter = [0.0, 0.3, 0.5]\n[controller]\nkind = "k"\n'
).format(q0=", ".join(repr(x) for x in UR5_Q0))


def test_plant_table_builds_the_mujoco_plant_and_json_reports_contacts(tmp_path: Path) -> None:
    text = UR5_TOML + '[plant]\nkind = "mujoco"\ninner = "pd"\nintegrator = "implicitfast"\n'
    (tmp_path / "s.toml").write_text(text)
    scn = load_scenario(tmp_path / "s.toml")
    assert isinstance(scn.plant, MujocoPlant)
    assert scn.plant.describe()["integrator"] == "MuJoCo implicitfast"
    assert scn.with_overrides(plant="dynamic").plant.kind == "dynamic"  # type: ignore[union-attr]
    code, out, err = run_cli(["simulate", "s.toml", "--json", "--quiet"], tmp_path)
    assert code == 0, err
    result = json.loads(out)
    assert result["plant"]["kind"] == "mujoco" and result["plant"]["inner"] == "pd"
    assert result["contacts"] == {"count": 0, "first_time": None, "max_penetration": 0.0}
    code, out, err = run_cli(
        ["simulate", "s.toml", "--plant", "dynamic", "--integrator", "rk4"], tmp_path
    )
    assert code == 2 and "integrator: only used with the mujoco plant" in err


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ('integrator = "rk5"', r'\[plant\] integrator: expected one of "euler", "implicitfast"'),
        ('kind = "dynamic"\nintegrator = "rk4"', r'\[plant\] integrator: only used with kind = "m'),
    ],
)
def test_bad_integrator_in_the_file_exits_2(tmp_path: Path, table: str, message: str) -> None:
    kind = "" if "kind" in table else 'kind = "mujoco"\n'
    (tmp_path / "s.toml").write_text(UR5_TOML + "[plant]\n" + kind + table + "\n")
    code, _, err = run_cli(["simulate", "s.toml"], tmp_path)
    assert code == 2 and re.search(message, err), err


def test_comau_without_inertias_exits_2_naming_the_links(tmp_path: Path) -> None:
    code, _, err = run_cli(["simulate", "paper", "--plant", "mujoco"], tmp_path)
    assert code == 2
    assert "the mujoco plant needs the inertia" in err
    assert "link_1, link_2, link_3, link_4, link_5, link_6 have none" in err


def test_a_mesh_mujoco_cannot_read_exits_2_naming_the_file(tmp_path: Path) -> None:
    """The UR5's URDF with one collision mesh swapped for its COLLADA visual: exit 2 naming
    the .dae file; a mesh that is not there: exit 2 naming it too."""
    robot = dqlqr.load_robot("ur5")
    text = Path(robot.urdf_path).read_text()  # type: ignore[arg-type]
    collada = "ur5/collision/forearm.stl"
    assert collada in text
    cases = {"ur5/visual/forearm.dae": "cannot read the mesh file", "ur5/x/none.stl": "mesh"}
    for swap, what in cases.items():
        (tmp_path / "ur5.urdf").write_text(text.replace(collada, swap))
        toml = UR5_TOML.replace(
            'name = "ur5"',
            f'urdf = "ur5.urdf"\nframe = "tool0"\npackage_dirs = ["{robot.package_dirs[0]}"]',
        )
        (tmp_path / "s.toml").write_text(toml + '[plant]\nkind = "mujoco"\n')
        code, _, err = run_cli(["simulate", "s.toml"], tmp_path)
        assert code == 2, err
        assert what in err and swap.split("/")[-1] in err, err
        assert "Traceback" not in err


def test_without_mujoco_the_plant_says_how_to_install(monkeypatch, tmp_path: Path) -> None:
    import sys

    (tmp_path / "s.toml").write_text(UR5_TOML + '[plant]\nkind = "mujoco"\n')
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises
    code, out, err = run_cli(["simulate", "s.toml"], tmp_path)
    assert code == 2 and out == ""
    assert 'pip install "dqlqr[mujoco]"' in err and "Traceback" not in err


def test_help_and_the_other_plants_do_not_import_mujoco() -> None:
    import subprocess
    import sys

    code = (
        "import sys; from typer.testing import CliRunner; from dqlqr_cli.app import app; "
        "CliRunner().invoke(app, ['--help']); import dqlqr.scenario, dqlqr.loop; "
        "print('mujoco' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_table_through_the_path_contacts_unconstrained_none_with_the_qp() -> None:
    """examples/mujoco/table.py, 1.5 s of it (the reference 10 cm under the table top by then)
    at a 0.2 ms plant step: the unconstrained run touches the table (count > 0, the wrist
    among the pairs, penetration under 1 cm), the run with the QP's obstacle rows never does
    and keeps the tool frame above the table by the rows' margin plus radius (6.5 cm)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "examples" / "mujoco" / "table.py"
    spec = importlib.util.spec_from_file_location("mujoco_table_example", path)
    assert spec is not None and spec.loader is not None
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    traces = example.runs(horizon=1.5, plant_step=2e-4)
    free, qp = (traces[k].meta["plant"]["contacts"] for k in ("unconstrained", "QP"))
    assert free["count"] > 0 and 0.8 < free["first_time"] < 1.1
    assert 0.0 < free["max_penetration"] < 0.01
    assert any("wrist" in pair for pair in traces["unconstrained"].meta["plant"]["contact_pairs"])
    assert qp == {"count": 0, "first_time": None, "max_penetration": 0.0}
    z = dq.translation(traces["QP"].h)[:, 2]
    assert z.min() > 0.065 - 1e-3


def test_a_continuous_joint_is_a_hinge_angle_in_mujoco(tmp_path: Path) -> None:
    """The UR5 with its wrist 3 continuous (Pinocchio: nq = 7, (cos, sin) for that joint;
    MuJoCo: a hinge angle): the measured configuration is Pinocchio's, and a 0.2 s fall
    agrees with the dynamic plant's to 1e-9."""
    ur5 = dqlqr.load_robot("ur5")
    text = Path(ur5.urdf_path).read_text()  # type: ignore[arg-type]
    old = '<joint name="wrist_3_joint" type="revolute">'
    assert old in text
    (tmp_path / "ur5.urdf").write_text(text.replace(old, old.replace("revolute", "continuous")))
    robot = dqlqr.load_robot(
        urdf=tmp_path / "ur5.urdf", frame="tool0", package_dirs=list(ur5.package_dirs)
    )
    assert (robot.nq, robot.nv) == (7, 6)
    q0 = robot.configuration(np.array(UR5_TARGET))[None]
    final = {}
    for plant in (DynamicPlant(step=1e-4), MujocoPlant(step=1e-4, contacts=False)):
        plant.start(robot, q0, 0.01, 5)
        np.testing.assert_allclose(plant.measured(), q0, rtol=0, atol=1e-15)
        plant.advance_with_torque(np.zeros(6), 2000)
        final[plant.kind] = plant.true_state()[0][0]
    assert final["mujoco"].shape == (7,)
    assert np.max(np.abs(final["mujoco"] - final["dynamic"])) < 1e-9


def test_a_run_that_starts_in_contact_warns_naming_the_pair_and_its_depth(tmp_path: Path) -> None:
    """A post (a sphere only in the world: avoid = false, so the start check lets it be) through
    the UR5's forearm at q0: the run warns that it starts in contact, naming the post and the
    link, with MuJoCo's depth; coal (Pinocchio's collision library, on the same convex hull)
    gives the same depth. A folded arm (the wrist on the upper arm) starts in contact with
    itself and says so; the arm at its usual start says nothing."""
    import coal
    import pinocchio as pin

    from dqlqr.feasibility import run_warnings

    post = '[[obstacles]]\nname = "post"\nkind = "sphere"\ncenter = [0.29, 0.045, 0.42]\n'
    (tmp_path / "s.toml").write_text(
        '[robot]\nname = "ur5"\nq0 = [0.1, -1.3, 1.7, -1.8, -1.67, 0.4]\n[time]\nhorizon = 0.01\n'
        '[trajectory]\nat = "start"\n[plant]\nkind = "mujoco"\n'
        + post
        + "radius = 0.04\navoid = false\n"
    )
    scn = load_scenario(tmp_path / "s.toml")
    trace = scn.simulate()
    (warning,) = [w for w in run_warnings(trace, scn.robot) if w["kind"] == "start_contact"]
    assert warning["pairs"] == ["post/forearm_link"]
    assert "post/forearm_link (" in warning["message"] and "mm deep" in warning["message"]
    robot = scn.robot
    geoms = robot.collision_model
    data = geoms.createData()
    pin.updateGeometryPlacements(robot.model, robot.model.createData(), geoms, data, scn.q0)
    i = [g.name for g in geoms.geometryObjects].index("forearm_link_0")
    mesh = geoms.geometryObjects[i].geometry
    mesh.buildConvexHull(True, "Qt")  # MuJoCo collides a mesh's convex hull
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    request.enable_signed_distance = True
    placement = data.oMg[i]
    signed = coal.distance(
        mesh.convex,
        coal.Transform3s(placement.rotation, placement.translation),
        coal.Sphere(0.04),
        coal.Transform3s(np.eye(3), np.array([0.29, 0.045, 0.42])),
        request,
        result,
    )
    assert warning["depth"] == pytest.approx(-signed, abs=1e-6) and warning["depth"] > 0.05

    folded = MujocoPlant()
    folded.start(robot, np.array([[0.0, -0.3, 2.9, 0.0, 0.0, 0.0]]), STEP, 1)
    pairs = [c["pair"] for c in folded.describe(run=0)["start_contacts"]]
    assert "upper_arm_link/wrist_2_link" in pairs
    clear = MujocoPlant()
    clear.start(robot, scn.q0[None], STEP, 1)
    assert clear.describe(run=0)["start_contacts"] == []
