"""What a constrained run reports (issue 21): ``simulate --json`` "constraints", the trace's
distances and active rows, sweep columns, playback's obstacles, the distances panel; and the
dynamic plant's position limits."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import meshcat
import numpy as np
import pinocchio as pin
import pytest

import dqlqr
from cli_runner import run_cli
from dqlqr.constraints import Plane, Sphere
from dqlqr.control import FeedforwardController
from dqlqr.limits import JointLimits
from dqlqr.loop import Trace, simulate
from dqlqr.loop.plant import DynamicPlant
from dqlqr.viz import figures, playback
from reference_motion import UR5_Q0, ur5_motion

#: The UR5 starting at UR5_Q0 with its tool at (0.541, 0.156, 0.249); a wall at x = 0.50 in the
#: way of the K controller going to the set point 0.25 m along -x.
SCENARIO = """
[robot]
name = "ur5"
q0 = {q0}
[time]
horizon = 0.5
[trajectory]
kind = "csv"
path = "ref.csv"
[controller]
kind = "k"
[limits]
velocity_scale = 0.8
[[obstacles]]
name = "wall"
kind = "plane"
point = [0.50, 0.0, 0.0]
normal = [1.0, 0.0, 0.0]
margin = 0.02
[[obstacles]]
name = "ball"
kind = "sphere"
center = [0.9, 0.9, 0.9]
radius = 0.05
avoid = false
"""


def write_scenario(folder: Path) -> Path:
    robot = dqlqr.load_robot("ur5")
    h = robot.pose(np.array(UR5_Q0))
    p = dqlqr.dualquat.translation(h) + [-0.25, 0.0, 0.0]
    r = h[:4] * (1 if h[0] >= 0 else -1)
    rows = [[t, *p, *r] for t in np.linspace(0.0, 0.5, 51)]
    np.savetxt(folder / "ref.csv", rows, delimiter=",", header="t,x,y,z,qw,qx,qy,qz", comments="")
    path = folder / "scenario.toml"
    path.write_text(SCENARIO.format(q0=list(UR5_Q0)))
    return path


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("constrained")
    write_scenario(folder)
    return folder


@pytest.fixture(scope="module")
def result(folder: Path) -> dict[str, Any]:
    code, out, err = run_cli(
        ["simulate", "scenario.toml", "--json", "--out", "trace.npz", "--quiet"], folder
    )
    assert code == 0, err
    return json.loads(out)


def test_simulate_json_reports_the_constraints(result: dict[str, Any], folder: Path) -> None:
    c = result["constraints"]
    assert (c["method"], c["solver"]) == ("qp", "daqp")
    assert c["active_steps"] > 50 and c["infeasible_steps"] == 0
    assert c["position_crossing"] == 0.0  # the kinematic arm
    wall, ball = c["obstacles"]
    assert (wall["name"], wall["margin"], ball["name"], ball["avoid"]) == (
        "wall",
        0.02,
        "ball",
        False,
    )
    # min_distance: recomputed from the saved trace's q by Pinocchio
    trace = Trace.load(folder / "trace.npz")
    robot = dqlqr.load_robot("ur5")
    data = robot.model.createData()
    x = []
    for q in trace.q:
        pin.framesForwardKinematics(robot.model, data, q)
        x.append(data.oMf[robot.frame_id].translation.copy())
    x = np.array(x)
    assert wall["min_distance"] == pytest.approx((x[:, 0] - 0.5).min(), abs=1e-12)
    ball_d = np.linalg.norm(x - [0.9, 0.9, 0.9], axis=1) - 0.05
    assert ball["min_distance"] == pytest.approx(ball_d.min(), abs=1e-12)
    assert wall["min_distance"] >= 0.02 - 1e-3


def test_the_trace_file_keeps_distances_and_active_rows(
    result: dict[str, Any], folder: Path
) -> None:
    trace = Trace.load(folder / "trace.npz")
    d = trace.records["distances"]
    assert d.shape == (trace.t.size, 2)
    active = trace.records["constraint_obstacles"][:, 0].astype(bool)
    assert active.sum() > 0
    # an active wall row is one whose distance sits near the margin
    assert np.all(d[active, 0] < 0.05)
    assert trace.meta["constraints"]["pairs"][0] == {
        "obstacle": "wall",
        "frame": "tool0",
        "radius": 0.0,
    }
    assert trace.records["constraint_joints"].shape == (trace.t.size, 6)


def test_text_output_names_the_constraints(folder: Path) -> None:
    code, out, _ = run_cli(["simulate", "scenario.toml", "--quiet"], folder)
    assert code == 0
    assert "constraints (qp, daqp): active on" in out and "'wall' at 0.02" in out


def test_sweep_gets_the_same_columns(folder: Path) -> None:
    code, _, err = run_cli(
        ["sweep", "scenario.toml", "--over", "controller.k=5,10", "-o", "s.csv", "--quiet"],
        folder,
    )
    assert code == 0, err
    import csv

    rows = list(csv.DictReader((folder / "s.csv").open()))
    assert len(rows) == 2
    for row in rows:
        assert float(row["min_distance[wall]"]) >= 0.02 - 1e-3
        assert float(row["active_steps"]) > 0 and float(row["infeasible_steps"]) == 0
        assert "min_distance[ball]" in row


class _Window:
    def __init__(self) -> None:
        self.commands: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        self.commands.append(command.lower())


@pytest.mark.usefixtures("result")  # writes trace.npz
def test_playback_draws_the_obstacles(folder: Path) -> None:
    trace = Trace.load(folder / "trace.npz")
    window = _Window()
    playback.build_scene(meshcat.Visualizer(window=window), None, trace)
    objects = {c["path"]: c["object"] for c in window.commands if c["type"] == "set_object"}
    transforms = {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T
        for c in window.commands
        if c["type"] == "set_transform"
    }
    wall = f"/meshcat/{playback.OBSTACLES_NODE}/wall"
    ball = f"/meshcat/{playback.OBSTACLES_NODE}/ball"
    assert objects[ball]["geometries"][0]["type"] == "SphereGeometry"
    assert objects[ball]["geometries"][0]["radius"] == pytest.approx(0.05)
    np.testing.assert_allclose(transforms[ball][:3, 3], [0.9, 0.9, 0.9])
    assert objects[wall]["geometries"][0]["type"] == "BoxGeometry"
    # the slab's thin axis (its z) along the plane's normal, through its point
    np.testing.assert_allclose(transforms[wall][:3, 2], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(transforms[wall][:3, 3], [0.5, 0.0, 0.0])


@pytest.mark.usefixtures("result")  # writes trace.npz
def test_plot_adds_the_distances_panel(folder: Path) -> None:
    trace = Trace.load(folder / "trace.npz")
    arrays = figures.panel_arrays("run", trace)
    np.testing.assert_array_equal(arrays["distances"], trace.records["distances"])
    np.testing.assert_array_equal(arrays["margins"], [0.02, 0.0])
    path = figures.plot_trace({"run": trace}, folder / "fig.png")
    assert path.stat().st_size > 10_000


# --------------------------------------------------------------------------- dynamic plant


def test_on_the_dynamic_plant_position_limits_hold_to_the_lag(tmp_path: Path) -> None:
    """The position rows use the measured q; the dynamic plant follows qdot with a lag, so the
    joint may pass the limit by what the lag carries: measured here, and bounded."""
    robot = dqlqr.load_robot("ur5")
    upper = robot.upper_limits.copy()
    upper[2] = 1.9
    limits = JointLimits.from_robot(robot, upper=upper)
    plant = DynamicPlant(step=1e-4)
    trace = simulate(
        robot,
        np.array(UR5_Q0),
        ur5_motion(),
        FeedforwardController(20.0),
        1.0,
        1e-3,
        limits=limits,
        plant=plant,
    )
    over = float(trace.q[:, 2].max() - 1.9)
    # measured here: the elbow passes 1.9 rad by 4.7e-4 rad (computed-torque loop, bandwidth
    # 200 rad/s, 0.1 ms plant steps; 3.3e-3 rad with a latency of 2 periods): the velocity
    # loop's lag carries the joint on after its command drops to the limit's row
    assert 0.0 < over < 2e-3
    assert trace.meta["constraints"]["position_crossing"] == pytest.approx(over)  # not silent
    assert trace.meta["constraints"]["active_steps"] > 0


def test_obstacles_without_limits_and_the_scale_method(folder: Path) -> None:
    robot = dqlqr.load_robot("ur5")
    wall = Plane(name="wall", point=[0.5, 0, 0], normal=[1, 0, 0], margin=0.02)
    scn = dqlqr.load_scenario(folder / "scenario.toml")
    for limits in (None, JointLimits.from_robot(robot, method="scale", velocity_scale=0.8)):
        trace = simulate(
            robot, scn.q0, scn.trajectory, dqlqr.ProportionalController(10.0), 0.5, 1e-3,
            limits=limits, obstacles=[wall, Sphere(name="far", center=[2, 2, 2], radius=0.1)],
        )  # fmt: skip
        assert trace.meta["constraints"]["obstacles"][0]["min_distance"] >= 0.02 - 1e-3
        if limits is not None:
            assert np.all(np.abs(trace.qdot) <= limits.velocity * (1 + 1e-12))


CROSSING = """[robot]
name = "ur5"
q0 = [0.1, -1.3, 1.7, -1.8, -1.67, 0.4]
[time]
horizon = 0.5
[trajectory]
kind = "paper"
at = "start"
[controller]
kind = "kff"
k = 20.0
[limits]
acceleration = [{a}, {a}, {a}, {a}, {a}, {a}]
[[obstacles]]
name = "screen"
kind = "plane"
point = [0.43, 0.0, 0.0]
normal = [1.0, 0.0, 0.0]
margin = 0.03
frames = ["tool0", "wrist_3_link"]
"""


def test_an_obstacle_crossed_on_infeasible_steps_warns_with_its_depth(tmp_path: Path) -> None:
    """The reference runs 9 cm past a screen the tool starts 11 cm from, the joints allowed
    3 rad/s^2: the rows cannot all hold, the screen's give way, and the run warns naming the
    screen, the frame and the depth inside the margin (on stderr and in --json); the report's
    min_distance is the one Pinocchio gives from the trace's q, and its infeasible steps are
    the trace's flag-32 steps. With 50 rad/s^2 the margin holds and nothing is said."""
    (tmp_path / "s.toml").write_text(CROSSING.format(a=3.0))
    code, out, err = run_cli(["simulate", "s.toml", "--json", "--out", "t.npz"], tmp_path)
    assert code == 0, err
    result = json.loads(out)
    trace = Trace.load(tmp_path / "t.npz")
    report = result["constraints"]
    flags = np.asarray(trace.limit_flags, dtype=np.int64)
    assert report["infeasible_steps"] == np.count_nonzero(flags & 32) > 0
    robot = dqlqr.load_robot("ur5")
    model, data = robot.model, robot.model.createData()
    ids = [model.getFrameId(f) for f in ("tool0", "wrist_3_link")]
    heights = []
    for q in trace.q:
        pin.framesForwardKinematics(model, data, q)
        heights.append([data.oMf[i].translation[0] - 0.43 for i in ids])
    d = np.array(heights)
    assert report["obstacles"][0]["min_distance"] == pytest.approx(d.min(), abs=1e-12)
    k, j = np.unravel_index(np.argmin(d), d.shape)
    (warning,) = [w for w in result["warnings"] if w["kind"] == "obstacle"]
    assert (warning["obstacle"], warning["frame"]) == ("screen", ["tool0", "wrist_3_link"][j])
    assert warning["depth"] == pytest.approx(0.03 - d.min(), abs=1e-12) and warning["depth"] > 0.01
    assert warning["t"] == pytest.approx(trace.t[k])
    assert warning["infeasible_steps"] == report["infeasible_steps"]
    assert f"{warning['depth'] * 1e3:.3g} mm inside its margin 0.03 m" in err
    assert "obstacle 'screen'" in err and f"on {report['infeasible_steps']} steps" in err

    (tmp_path / "s.toml").write_text(CROSSING.format(a=50.0))
    code, out, err = run_cli(["simulate", "s.toml", "--json"], tmp_path)
    result = json.loads(out)
    assert code == 0 and result["constraints"]["infeasible_steps"] == 0
    assert result["constraints"]["obstacles"][0]["min_distance"] >= 0.03 - 1e-6
    assert not [w for w in result["warnings"] if w["kind"] == "obstacle"] and "screen" not in err


def test_a_live_run_that_crosses_an_obstacle_warns_as_simulate_does(tmp_path: Path) -> None:
    """The same screen and 3 rad/s^2 on ``dqlqr run --arm sim`` (0.5 s at 250 Hz): the run
    warns naming the screen and the depth, on stderr and in ``--json``'s ``warnings``, the
    depth being the margin less the report's min_distance."""
    (tmp_path / "s.toml").write_text(CROSSING.format(a=3.0))
    args = ["run", "s.toml", "--arm", "sim", "--rate", "250", "--duration", "0.5", "--json"]
    code, out, err = run_cli(args, tmp_path)
    assert code == 0, err
    result = json.loads(out)
    (warning,) = [w for w in result["warnings"] if w["kind"] == "obstacle"]
    closest = result["constraints"]["obstacles"][0]["min_distance"]
    assert warning["obstacle"] == "screen" and warning["depth"] > 0.005
    assert warning["depth"] == pytest.approx(0.03 - closest, abs=1e-12)
    assert "obstacle 'screen'" in err and "inside its margin 0.03 m" in err
