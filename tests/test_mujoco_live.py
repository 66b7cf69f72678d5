"""``dqlqr run --arm mujoco``: the MuJoCo arm on the wall clock against the live loop (issue 22's
runner, :mod:`dqlqr.live`), checked against the same closed loop simulated."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import dqlqr
from cli_runner import run_cli
from dqlqr.loop.mujoco import MujocoPlant

UR5_TOML = """[robot]
name = "ur5"
q0 = [0.1, -1.3, 1.7, -1.8, -1.67, 0.4]
[time]
horizon = 1.0
step = 0.002
[trajectory]
kind = "csv"
path = "ref.csv"
[controller]
kind = "k"
[plant]
kind = "mujoco"
step = 0.0005
"""
REF = Path(__file__).resolve().parents[1] / "examples" / "ur5" / "ref.csv"


def scenario_folder(tmp_path: Path) -> Path:
    """The UR5 example's reference, 1 s of it, on the mujoco plant at a 0.5 ms step."""
    (tmp_path / "ref.csv").write_text(REF.read_text())
    (tmp_path / "s.toml").write_text(UR5_TOML)
    return tmp_path


def test_mujoco_arm_steps_to_the_wall_clock(tmp_path: Path) -> None:
    """The MuJoCo arm's time is whole plant steps of its clock (a fake one here), and the arm
    follows the held command through the inner loop: after 0.2 s of a held 0.5 rad/s on one
    joint, that joint has moved 0.1 rad (less the first-order lag, 1 / 200 s of it), the
    others held; stopped, it brakes to rest."""
    from dqlqr.live import make_arm

    scn = dqlqr.load_scenario(scenario_folder(tmp_path) / "s.toml")
    now = [100.0]
    arm = make_arm("mujoco", scn, duration=1.0, clock=lambda: now[0])
    assert isinstance(arm.plant, MujocoPlant)
    t0, q0 = arm.read()
    assert t0 == 0.0
    qdot = np.zeros(6)
    qdot[0] = 0.5
    arm.command(qdot)
    now[0] += 0.2
    t, q = arm.read()
    assert t == pytest.approx(0.2, abs=5e-4)
    assert q[0] - q0[0] == pytest.approx(0.5 * (0.2 - 1 / 200), abs=2e-3)
    np.testing.assert_allclose(q[1:], q0[1:], atol=2e-3)
    arm.stop()
    now[0] += 0.1
    _, q1 = arm.read()
    now[0] += 0.1
    _, q2 = arm.read()
    assert arm.stopped and np.max(np.abs(q2 - q1)) < 1e-6


def test_run_arm_mujoco_matches_simulate(tmp_path: Path) -> None:
    """``dqlqr run --arm mujoco`` for 1 s at 500 Hz against ``dqlqr simulate`` of the same
    scenario on the same plant: Err. and Vel. within 1% (5% when the machine stalled the
    loop: its periods are the machine's, the simulation's exact); the COMAU (no inertias)
    exits 2 naming its links."""
    pytest.importorskip("dqlqr.live.runner", reason="the live runner (branch clock) not merged")
    scenario_folder(tmp_path)
    code, out, err = run_cli(
        ["run", "s.toml", "--arm", "mujoco", "--rate", "500", "--duration", "1", "--json"],
        tmp_path,
    )
    assert code == 0, err
    got = json.loads(out)
    code, out, err = run_cli(["simulate", "s.toml", "--json", "--quiet"], tmp_path)
    assert code == 0, err
    base = json.loads(out)
    timing = got["timing"]
    # as the live loop's own test: 1% on a machine that keeps the loop to its clock (at most 1%
    # of the slots skipped), 5% when the other processes on the machine stalled it (said so)
    tol = 0.01 if timing["skipped"] <= 5 else 0.05
    for key in ("error", "velocity"):
        assert got["metrics"][key] == pytest.approx(base["metrics"][key], rel=tol), timing
    if tol > 0.01:
        import warnings

        warnings.warn(f"the live loop was stalled by the machine: {timing}", stacklevel=1)
    code, _, err = run_cli(["run", "paper", "--arm", "mujoco", "--duration", "1"], tmp_path)
    assert code == 2 and "link_1, link_2, link_3, link_4, link_5, link_6 have none" in err


def test_run_json_reports_contacts_and_constraints(tmp_path: Path) -> None:
    """``dqlqr run --arm mujoco --json`` reports the contacts as ``simulate --json`` does: a
    ball of 3 cm about the tool's start (not avoided) touches the wrist from the start; the
    deepest penetration is the same as the simulated run's, and the obstacle's closest distance
    is the per-cycle distances' smallest (the tool's centre inside the ball: -radius)."""
    from dqlqr import dualquat as dq

    scenario_folder(tmp_path)
    robot = dqlqr.load_robot("ur5")
    p = dq.translation(robot.pose(np.array([0.1, -1.3, 1.7, -1.8, -1.67, 0.4])))
    ball = (
        '[[obstacles]]\nname = "ball"\nkind = "sphere"\n'
        f"center = {[float(x) for x in p]}\nradius = 0.03\navoid = false\n"
    )
    text = (tmp_path / "s.toml").read_text().replace("horizon = 1.0", "horizon = 0.4")
    (tmp_path / "s.toml").write_text(text + ball)
    code, out, err = run_cli(
        ["run", "s.toml", "--arm", "mujoco", "--rate", "250", "--json", "--out", "t.npz"],
        tmp_path,
    )
    assert code == 0, err
    got = json.loads(out)
    code, out, err = run_cli(["simulate", "s.toml", "--json", "--quiet"], tmp_path)
    assert code == 0, err
    base = json.loads(out)
    c, b = got["contacts"], base["contacts"]
    assert c["count"] >= 0.9 * got["cycles"] and b["count"] >= 0.9 * base["steps"]
    assert c["first_time"] <= 2 / 250  # the first read is before any plant step
    assert c["max_penetration"] == pytest.approx(b["max_penetration"], abs=1e-3)
    (obstacle,) = got["constraints"]["obstacles"]
    d = dqlqr.Trace.load(tmp_path / "t.npz").records["distances"]
    assert obstacle["min_distance"] == pytest.approx(float(d.min())) == pytest.approx(-0.03)
