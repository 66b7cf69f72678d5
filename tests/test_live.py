"""The live loop (dqlqr.live): its safety behaviour, timing records, and agreement with simulate."""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import dqlqr
from dqlqr import live
from dqlqr.errors import InputError
from dqlqr.live.arm import ARMS


@pytest.fixture(scope="module")
def paper():
    return dqlqr.load_scenario("paper")


@pytest.fixture(scope="module")
def short(paper):
    return paper.with_overrides(horizon=1.0)


class RecordingArm(live.SimArm):
    """The kinematic sim arm that keeps every command it got and can fail on a read."""

    def __init__(self, scenario, fail_on=None, nan_on=None, slow_from=None, **kw):
        super().__init__(scenario.robot, scenario.q0, **kw)
        self.reads = 0
        self.commands: list[np.ndarray] = []
        self.stops = 0
        self.fail_on, self.nan_on, self.slow_from = fail_on, nan_on, slow_from

    def read(self):
        self.reads += 1
        if self.fail_on is not None and self.reads == self.fail_on:
            raise ConnectionError("lost the arm")
        if self.slow_from is not None and self.reads >= self.slow_from:
            time.sleep(0.01)  # two periods at 200 Hz
        t, q = super().read()
        if self.nan_on is not None and self.reads == self.nan_on:
            q = q * np.nan
        return t, q

    def command(self, qdot):
        self.commands.append(np.array(qdot))
        super().command(qdot)

    def stop(self):
        self.stops += 1
        super().stop()


def raising_arm(scenario, **options):
    """For ``--arm raising``: fails on its 500th read."""
    return RecordingArm(scenario, fail_on=500)


def test_the_arm_protocol():
    assert isinstance(live.SimArm(dqlqr.load_robot("ur5"), np.zeros(6)), live.Arm)
    assert not isinstance(object(), live.Arm)
    with pytest.raises(InputError, match="expected one of mujoco, ros2, sim"):
        live.make_arm("nope", None)


def test_live_run_matches_simulate(paper):
    res = live.run(paper, live.make_arm("sim", paper), rate=1000, duration=3.0)
    assert res.exit_code == 0 and res.interrupted is None
    base = paper.simulate().meta["metrics"]
    got = res.trace.meta["metrics"]
    timing = res.timing
    # the bar: Err. and Vel. within 1% of simulate --step 0.001, on a machine that
    # keeps the loop to its clock (at most 1% of the slots skipped); a run the machine stalled
    # (the other processes on its two cores: commands held over several periods) to 5%, and
    # the test says so
    tol = 0.01 if timing["skipped"] <= 30 else 0.05
    assert abs(got["error"] / base["error"] - 1) < tol, timing
    assert abs(got["velocity"] / base["velocity"] - 1) < tol, timing
    if tol > 0.01:
        import warnings

        warnings.warn(f"the live loop was stalled by the machine: {timing}", stacklevel=1)
    for key in ("cycles", "missed", "compute_p50_us", "compute_p99_us", "compute_max_us"):
        assert key in timing
    assert timing["period_p99_us"] >= 999.0
    assert timing["cycles"] + timing["skipped"] == 3001
    assert res.trace.t[0] == 0.0
    assert res.trace.t[-1] <= 3.0 + timing["lateness_max_us"] * 1e-6 + 1e-4
    # the compute time of every cycle, and the periods between them
    rec = res.trace.records
    assert rec["compute_ns"].shape == (timing["cycles"],) and np.all(rec["compute_ns"] > 0)
    np.testing.assert_allclose(np.median(rec["period_ns"][1:]) / 1e6, 1.0, atol=0.01)  # ms


@pytest.fixture(scope="module")
def six(paper):
    return paper.with_overrides(horizon=6.0)


def test_an_arm_that_raises_on_its_500th_read(six, tmp_path):
    # 100 Hz for up to 6 s: 601 periods, so that the 500th read comes also on a loaded machine
    # that skips a few
    arm = RecordingArm(six, fail_on=500)
    out = tmp_path / "t.npz"
    res = live.run(six, arm, rate=100, duration=6.0, out=out)
    assert res.exit_code == 1
    assert "ConnectionError: lost the arm" in res.interrupted
    assert arm.stops == 1
    np.testing.assert_array_equal(arm.commands[-1], np.zeros(6))
    assert len(arm.commands) == 499 + 1  # 499 cycles, then the zero
    trace = dqlqr.Trace.load(out)
    assert trace.t.size == 499
    assert trace.meta["interrupted"] == res.interrupted
    assert trace.meta["safety"]["stop_called"] and trace.meta["safety"]["commanded_zero"]


def test_cli_with_an_arm_that_raises(short, tmp_path, monkeypatch):
    from cli_runner import run_cli

    monkeypatch.setitem(ARMS, "raising", "test_live:raising_arm")
    code, _out, err = run_cli(
        ["run", "paper", "--horizon", "6", "--rate", "100", "--arm", "raising", "--out", "t.npz"],
        tmp_path,
    )
    assert code == 1
    assert err.strip().count("\n") == 0, err  # one line
    assert err.startswith("dqlqr: error: the arm's read() raised ConnectionError: lost the arm")
    assert "wrote t.npz (499 cycles)" in err
    assert dqlqr.Trace.load(tmp_path / "t.npz").t.size == 499


def test_a_non_finite_command_is_never_sent(short):
    ctrl = short.controller()
    law_at = ctrl.law_at

    def broken(t, h_d, dh_d):  # a law that overflows after 20 ms
        G, f = law_at(t, h_d, dh_d)
        return G, f * (np.inf if t > 0.0195 else 1.0)

    ctrl.law_at = broken
    arm = RecordingArm(short)
    res = live.run(short, arm, rate=1000, duration=1.0, controller=ctrl)
    assert res.exit_code == 1 and res.interrupted.startswith("non-finite command at t = ")
    assert res.interrupted.endswith(" s (not sent)")
    assert 0.0195 < float(res.interrupted.split("t = ")[1].split(" s")[0]) < 0.5
    assert res.trace.t[-1] <= 0.0195
    assert all(np.isfinite(c).all() for c in arm.commands)
    np.testing.assert_array_equal(arm.commands[-1], np.zeros(6))
    assert arm.stops == 1


def test_a_non_finite_measurement_stops_the_run(short):
    arm = RecordingArm(short, nan_on=20)
    res = live.run(short, arm, rate=1000, duration=1.0)
    assert res.exit_code == 1
    assert "the controller raised InputError: q: entries [0, 1, 2, 3, 4, 5] are not finite" in (
        res.interrupted
    )
    assert res.trace.t.size == 19 and arm.stops == 1
    np.testing.assert_array_equal(arm.commands[-1], np.zeros(6))


def test_consecutive_misses_stop_the_run(short):
    arm = RecordingArm(short, slow_from=30)  # from the 30th read on, 10 ms a read at 200 Hz
    res = live.run(short, arm, rate=200, duration=1.0, max_missed=3)
    assert res.exit_code == 1
    assert res.interrupted.startswith("3 consecutive deadline misses")
    # the three slow reads end it (a loaded machine may have missed three in a row before)
    assert res.timing["missed"] >= 3 and 3 <= res.trace.t.size <= 29 + 3
    assert arm.stops == 1


def test_no_garbage_collection_inside_the_loop(short):
    seen = []
    was = gc.isenabled()
    live.run(
        short,
        live.make_arm("sim", short),
        rate=500,
        duration=0.1,
        on_cycle=lambda i, t, q: seen.append(gc.isenabled()),
    )
    assert seen and not any(seen)
    assert gc.isenabled() == was


def test_realtime_priority_is_reported(short):
    res = live.run(short, live.make_arm("sim", short), rate=500, duration=0.05, realtime=True)
    rt = res.trace.meta["realtime"]
    assert rt["requested"] is True
    assert rt["granted"] or "SCHED_FIFO refused" in rt["reason"]
    if rt["granted"]:  # restored after the run
        assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_bad_inputs(short):
    arm = live.make_arm("sim", short)
    with pytest.raises(InputError, match="duration: 2 s is longer than the scenario's horizon"):
        live.run(short, arm, rate=100, duration=2.0)
    with pytest.raises(InputError, match="rate"):
        live.run(short, arm, rate=0, duration=1.0)
    with pytest.raises(InputError, match="max_missed"):
        live.run(short, arm, rate=100, duration=1.0, max_missed=0)


def test_ctrl_c_to_a_subprocess(tmp_path):
    out = tmp_path / "t.npz"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dqlqr_cli.app", "run", "paper", "--horizon", "20",
         "--rate", "100", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True, cwd=tmp_path,
    )  # fmt: skip
    time.sleep(6.0)  # loading and planning (about 2 s here), then the loop
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr.strip().count("\n") == 0, stderr
    assert stderr.startswith("dqlqr: interrupted: interrupted by Ctrl-C (SIGINT)")
    trace = dqlqr.Trace.load(out)
    assert trace.meta["interrupted"].startswith("interrupted by Ctrl-C")
    assert 50 < trace.t.size < 2001
    assert trace.meta["safety"]["last_command"] == [0.0] * 6
    assert trace.meta["safety"]["stop_called"]


def test_cli_json(short, tmp_path):
    from cli_runner import run_cli

    code, out, err = run_cli(
        ["run", "paper", "--rate", "500", "--duration", "0.5", "--json", "--out", "t.npz"],
        tmp_path,
    )
    assert code == 0, err
    got = json.loads(out)
    assert set(got["timing"]) >= {
        "cycles", "missed", "compute_p50_us", "compute_p99_us", "compute_max_us", "period_p99_us"
    }  # fmt: skip
    assert got["interrupted"] is None and math.isfinite(got["metrics"]["error"])
    assert Path(tmp_path / "t.npz").exists()
    code, _, err = run_cli(["run", "paper", "--arm", "nope"], tmp_path)
    assert code == 2 and "--arm: expected one of mujoco, ros2, sim" in err
    code, _, err = run_cli(["run", "paper", "--duration", "5"], tmp_path)
    assert code == 2 and "--duration: 5 s is longer" in err


def test_the_live_loop_runs_the_constraint_stage(short):
    # the URDF's velocity limits at a quarter: the paper's run goes over them, the stage holds it
    scn = short.with_overrides(limits=True)
    import dataclasses

    from dqlqr.limits import JointLimits

    limits = JointLimits.from_robot(scn.robot, velocity_scale=0.25)
    scn = dataclasses.replace(scn, limits=limits)
    res = live.run(scn, live.make_arm("sim", scn), rate=500, duration=1.0)
    assert res.exit_code == 0
    vmax = 0.25 * scn.robot.velocity_limits
    assert np.all(np.abs(res.trace.qdot) <= vmax * (1 + 1e-9))
    report = res.trace.meta["constraints"]
    assert report["active_steps"] > 10
    offline = scn.simulate()
    assert offline.meta["constraints"]["active_steps"] > 10
    assert "constraint_joints" in res.trace.records


def test_view_shows_the_arm_from_another_process(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run(
        [sys.executable, "-m", "dqlqr_cli.app", "run", "paper", "--horizon", "0.5",
         "--rate", "100", "--view", "--json"],
        capture_output=True, env=env, text=True, cwd=tmp_path, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "meshcat: http://127.0.0.1:" in proc.stderr
    assert json.loads(proc.stdout)["timing"]["cycles"] > 10
