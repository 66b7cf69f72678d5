"""The live loop (dqlqr.live): its safety behaviour, timing records, and agreement with simulate."""

from __future__ import annotations

import gc
import json
import math
import os
import re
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
from dqlqr.limits import POSITION, SOLVED, VELOCITY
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
    assert res.interrupted.startswith(
        "the arm read joint positions [nan, nan, nan, nan, nan, nan] at t = "
    )
    assert res.interrupted.endswith("; expected 6 finite numbers")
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
    # the reports count the trace's flags, every cycle's (live) and every step's (offline)
    for trace in (res.trace, offline):
        flags = np.asarray(trace.limit_flags, dtype=np.int64)
        active = np.count_nonzero(flags & (SOLVED | VELOCITY | POSITION))
        assert trace.meta["constraints"]["active_steps"] == active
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


# ---------------------------------------------------------------- issue 29: an arm it cannot hurt
# The UR5 (example-robot-data) on a reference of these tests' own: a circle of 5 cm radius, one
# turn a second, about a point ``offset`` from the tool's start, the start's orientation held.

UR5_Q0 = [0.1, -1.3, 1.7, -1.8, -1.67, 0.4]


def ur5_folder(
    folder: Path, *, offset=(0.0, 0.0, 0.0), extra: str = "", q0=UR5_Q0, length: float = 2.0
) -> Path:
    """``folder/s.toml``: the UR5 at ``q0`` on the circle, the K controller (k = 20, nothing
    planned), 2 s at 5 ms (the reference runs ``length`` s); ``extra`` appended to the file."""
    from dqlqr import dualquat as dq

    robot = dqlqr.load_robot("ur5")
    h0 = robot.pose(np.array(q0))
    p0 = dq.translation(h0) + np.array(offset)
    quat = h0[:4] * np.sign(h0[0])
    t = np.arange(0.0, length + 1e-9, 0.01)
    p = p0 + 0.05 * np.column_stack(
        [np.sin(2 * np.pi * t), 1 - np.cos(2 * np.pi * t), np.zeros_like(t)]
    )
    rows = ["t,x,y,z,qw,qx,qy,qz"] + [
        ",".join(f"{v:.12g}" for v in (ti, *pi, *quat)) for ti, pi in zip(t, p, strict=True)
    ]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "ref.csv").write_text("\n".join(rows) + "\n")
    (folder / "s.toml").write_text(
        f'[robot]\nname = "ur5"\nq0 = {list(q0)}\n[time]\nhorizon = 2.0\nstep = 0.005\n'
        '[trajectory]\nkind = "csv"\npath = "ref.csv"\n[controller]\nkind = "k"\nk = 20.0\n' + extra
    )
    return folder / "s.toml"


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    """The UR5 on the circle about its start: within its velocity limits."""
    return dqlqr.load_scenario(ur5_folder(tmp_path_factory.mktemp("ur5")))


@pytest.fixture(scope="module")
def ur5_far(tmp_path_factory):
    """The circle 0.3 m from the tool's start: K's first commands ask for several times the
    UR5's velocity limits."""
    return dqlqr.load_scenario(ur5_folder(tmp_path_factory.mktemp("far"), offset=(0.3, 0, 0)))


class KinematicArm(live.Arm):
    """The kinematic arm (``q`` follows the held command exactly for the time that passed),
    on the monotonic clock from its first read, written here against the protocol: it keeps
    every command and counts its stops; subclasses break one thing."""

    def __init__(self, scenario):
        self.robot = scenario.robot
        self.q = np.array(scenario.q0, dtype=float)
        self.qdot = np.zeros(self.robot.nv)
        self.t0 = None
        self.last = 0.0
        self.reads = 0
        self.commands: list[np.ndarray] = []
        self.stops = 0

    def clock(self) -> float:
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = now
        return now - self.t0

    def read(self):
        self.reads += 1
        t = self.clock()
        self.q = self.q + self.qdot * (t - self.last)
        self.last = t
        return t, self.q.copy()

    def command(self, qdot):
        self.commands.append(np.array(qdot, dtype=float))
        self.qdot = np.array(qdot, dtype=float)

    def stop(self):
        self.stops += 1
        self.qdot = np.zeros(self.robot.nv)

    @property
    def at_rest(self) -> bool:
        return not np.any(self.qdot) and not np.any(self.commands[-1])


def assert_stopped_safely(arm, res, out, code, reason):
    """The end every way out must have: the exit code, the reason, a zero command then one
    stop(), the arm at rest, every command within the velocity limits, the trace on disk."""
    assert res.exit_code == code, res.interrupted
    assert res.interrupted is not None and reason in res.interrupted, res.interrupted
    assert arm.stops == 1 and arm.at_rest
    vmax = arm.robot.velocity_limits
    assert all(np.all(np.abs(c) <= vmax) for c in arm.commands)
    trace = dqlqr.Trace.load(out)
    assert trace.meta["interrupted"] == res.interrupted
    assert trace.t.size == res.trace.t.size
    assert trace.meta["safety"]["commanded_zero"]
    return trace


def test_every_command_within_the_velocity_limits(ur5_far, tmp_path):
    arm = KinematicArm(ur5_far)
    res = live.run(ur5_far, arm, rate=200, duration=0.3, out=tmp_path / "t.npz")
    assert res.exit_code == 0, res.interrupted
    vmax = ur5_far.robot.velocity_limits
    sent = np.array(arm.commands[:-1])  # the last: the zero of the stop
    assert np.all(np.abs(sent) <= vmax) and np.all(np.abs(res.trace.qdot) <= vmax)
    v = res.safety["velocity"]
    ratio = res.trace.records["speed_ratio"]
    assert v["bounded"] and v["peak_ratio"] > 3.0, v  # the controller asked for far more
    assert v["scaled_cycles"] == int(np.count_nonzero(ratio > 1.0)) >= 1
    # where scaled, the fastest joint (relative to its limit) runs at its limit
    fastest = np.max(np.abs(res.trace.qdot) / vmax, axis=1)
    np.testing.assert_allclose(fastest[ratio > 1.0], 1.0, rtol=1e-11)
    np.testing.assert_allclose(fastest[ratio <= 1.0], ratio[ratio <= 1.0], rtol=1e-12)
    # the first command against the same cycle unbounded (the same q0 at t = 0): the same
    # direction, scaled by the ratio
    free = KinematicArm(ur5_far)
    unbounded = live.run(ur5_far, free, rate=200, duration=0.02, velocity_limits=False)
    assert unbounded.safety["velocity"]["scaled_cycles"] == 0
    u0 = free.commands[0]
    assert np.max(np.abs(u0) / vmax) == pytest.approx(ratio[0], rel=1e-12)
    np.testing.assert_allclose(arm.commands[0], u0 / ratio[0], rtol=1e-11)


def test_opting_out_takes_the_live_key(tmp_path):
    scn = dqlqr.load_scenario(
        ur5_folder(tmp_path / "off", offset=(0.3, 0, 0), extra="[live]\nvelocity_limits = false\n")
    )
    assert scn.live_velocity_limits is False
    arm = KinematicArm(scn)
    res = live.run(scn, arm, rate=200, duration=0.05)
    assert res.exit_code == 0 and res.safety["velocity"]["scaled_cycles"] == 0
    assert np.max(np.abs(arm.commands[0]) / scn.robot.velocity_limits) > 3.0
    for extra, message in (
        (
            "[live]\nvelocity_limit = false\n",
            "[live] velocity_limit: unknown key, expected one of velocity_limits",
        ),
        (
            "[live]\nvelocity_limits = 0\n",
            "[live] velocity_limits: expected true (bound every command",
        ),
    ):
        with pytest.raises(dqlqr.DqlqrError, match=re.escape(message)):
            dqlqr.load_scenario(ur5_folder(tmp_path / str(len(extra)), extra=extra))


def test_cli_warns_once_when_it_scaled(tmp_path):
    from cli_runner import run_cli

    ur5_folder(tmp_path, offset=(0.3, 0, 0))
    code, out, err = run_cli(
        ["run", "s.toml", "--rate", "200", "--duration", "0.2", "--json", "--quiet"], tmp_path
    )
    assert code == 0, err
    assert err.count("times its velocity limit") == 1, err
    got = json.loads(out)
    v = got["safety"]["velocity"]
    assert f"joint {v['peak_joint']} for {v['peak_ratio']:.3g} times its velocity limit" in err
    assert f"{v['scaled_cycles']} of {got['cycles']} commands were scaled down" in err
    assert got["constraints"] is None and "contacts" not in got


class UnzeroedClock(KinematicArm):
    def clock(self):
        return time.monotonic()  # the machine's, not zeroed


class SteppingBack(KinematicArm):
    def clock(self):
        t = super().clock()
        return t - 0.4 if self.reads >= 12 else t


class JumpingAhead(KinematicArm):
    def clock(self):
        t = super().clock()
        return t + 0.5 if self.reads >= 12 else t


class NaNClock(KinematicArm):
    def clock(self):
        t = super().clock()
        return math.nan if self.reads == 12 else t


class JumpingJoint(KinematicArm):
    def read(self):
        t, q = super().read()
        if self.reads == 12:
            q[2] += 0.2
        return t, q


class ElsewhereAtStart(KinematicArm):
    def __init__(self, scenario):
        super().__init__(scenario)
        self.q[1] += 0.05  # not where the scenario starts it


class DriftingOut(KinematicArm):
    """Joint 0 creeps 5 mrad a read (within the jump tolerance) past its upper limit 2 pi."""

    def read(self):
        t, q = super().read()
        q[0] += 0.005 * self.reads
        return t, q


@pytest.mark.parametrize(
    ("arm_class", "reason"),
    [
        (UnzeroedClock, "the arm's clock started at t = "),
        (SteppingBack, "the arm's clock stepped back from t = "),
        (JumpingAhead, "the arm's clock jumped from t = "),
        (NaNClock, "the arm's clock read t = nan s; expected a finite time in seconds"),
        (JumpingJoint, "joint elbow_joint moved 0.18"),
        (DriftingOut, "joint shoulder_pan_joint is at 6.29"),
        (ElsewhereAtStart, "joint shoulder_lift_joint is at -1.25 at the first read, the scenario"),
    ],
)
def test_a_clock_or_joints_that_cannot_be_right_stop_the_arm(arm_class, reason, ur5_far, tmp_path):
    scn = ur5_far  # its commands are scaled to the velocity limits: checked on every one
    if arm_class is DriftingOut:
        q0 = [6.2, *UR5_Q0[1:]]
        scn = dqlqr.load_scenario(ur5_folder(tmp_path / "edge", q0=q0, offset=(0.3, 0, 0)))
    arm = arm_class(scn)
    out = tmp_path / "t.npz"
    res = live.run(scn, arm, rate=200, duration=1.0, out=out)
    trace = assert_stopped_safely(arm, res, out, 1, reason)
    if arm_class is UnzeroedClock:
        assert trace.t.size == 0 and "expected about 0 (within 0.025 s" in res.interrupted
    elif arm_class is ElsewhereAtStart:
        assert trace.t.size == 0 and "starts it at q0 = -1.3 (tolerance 0.01)" in res.interrupted
    elif arm_class is DriftingOut:
        assert "outside its URDF limits [-6.28319, 6.28319] (tolerance 0.01)" in res.interrupted
        assert np.all(trace.q[:, 0] <= 2 * np.pi + 0.01)
    else:
        assert trace.t.size == 11  # the 12th read stopped it, nothing computed from it
    if arm_class is SteppingBack:
        assert f"stepped back from t = {trace.t[-1]:.9g} s to " in res.interrupted


class Raising(KinematicArm):
    """Raises ``exc`` in ``method`` at its 12th call (``read``, ``command``) or in ``stop``."""

    def __init__(self, scenario, method, exc):
        super().__init__(scenario)
        self.method, self.exc, self.calls = method, exc, 0

    def _maybe(self, method):
        if method == self.method:
            self.calls += 1
            if method == "stop" or self.calls == 12:
                raise self.exc

    def read(self):
        self._maybe("read")
        return super().read()

    def command(self, qdot):
        self._maybe("command")
        super().command(qdot)

    def stop(self):
        super().stop()  # the arm did stop: the failure is the report of it
        self._maybe("stop")


@pytest.mark.parametrize(
    ("method", "exc", "code", "reason"),
    [
        ("read", KeyboardInterrupt(), 130, "the arm's read() raised KeyboardInterrupt"),
        ("read", SystemExit(3), 1, "the arm's read() raised SystemExit: 3"),
        ("command", ConnectionError("gone"), 1, "the arm's command() raised ConnectionError: gone"),
        ("command", KeyboardInterrupt(), 130, "the arm's command() raised KeyboardInterrupt"),
        ("command", SystemExit(), 1, "the arm's command() raised SystemExit"),
        (
            "stop",
            RuntimeError("brake fault"),
            1,
            "the arm's stop() raised RuntimeError: brake fault",
        ),
        ("stop", KeyboardInterrupt(), 1, "the arm's stop() raised KeyboardInterrupt"),
    ],
)
def test_every_way_out_stops_the_arm(method, exc, code, reason, ur5_far, tmp_path):
    arm = Raising(ur5_far, method, exc)
    out = tmp_path / "t.npz"
    res = live.run(ur5_far, arm, rate=200, duration=0.1, out=out)
    assert res.safety["velocity"]["scaled_cycles"] > 0  # the bound was at work
    trace = assert_stopped_safely(arm, res, out, code, reason)
    if method == "stop":  # the run itself finished: 21 cycles, then the stop that failed
        assert res.interrupted == reason and trace.t.size + res.timing["skipped"] == 21
        assert not trace.meta["safety"]["stop_called"]
    else:
        assert trace.t.size == 11
        assert trace.meta["safety"]["stop_called"]


class CtrlCAtRead(KinematicArm):
    """Ctrl-C (a real SIGINT to this process) at its 12th read; more in ``stop``."""

    def __init__(self, scenario, in_stop=0):
        super().__init__(scenario)
        self.in_stop, self.stopped_fully = in_stop, False

    def read(self):
        if self.reads == 11:
            os.kill(os.getpid(), signal.SIGINT)
        return super().read()

    def stop(self):
        for _ in range(self.in_stop):  # Ctrl-C again, during the safe stop: ignored
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
        super().stop()
        self.stopped_fully = True


def test_ctrl_c_and_again_during_the_safe_stop(ur5_far, tmp_path):
    arm = CtrlCAtRead(ur5_far, in_stop=2)
    out = tmp_path / "t.npz"
    res = live.run(ur5_far, arm, rate=200, duration=0.5, out=out)
    trace = assert_stopped_safely(arm, res, out, 130, "interrupted by Ctrl-C (SIGINT)")
    assert arm.stopped_fully and trace.meta["safety"]["interrupts"] == 3
    assert trace.t.size == 12  # the read the signal came in finished its cycle


def test_ctrl_c_during_start_up(ur5, tmp_path):
    ctrl = ur5.controller()
    law_at = ctrl.law_at
    sent = []

    def ctrl_c_once(t, h_d, dh_d):  # the controller's warm-up call: Ctrl-C comes meanwhile
        while len(sent) < signals:
            sent.append(1)
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
        return law_at(t, h_d, dh_d)

    ctrl.law_at = ctrl_c_once
    signals = 1
    arm = KinematicArm(ur5)
    out = tmp_path / "t.npz"
    res = live.run(ur5, arm, rate=200, duration=0.5, controller=ctrl, out=out)
    assert (
        res.exit_code == 130 and res.interrupted == "interrupted by Ctrl-C (SIGINT) during start-up"
    )
    assert arm.stops == 1 and arm.reads == 0 and dqlqr.Trace.load(out).t.size == 0
    sent.clear()
    signals = 2  # the second raises out of the start-up, the arm stopped first
    arm = KinematicArm(ur5)
    with pytest.raises(KeyboardInterrupt):
        live.run(ur5, arm, rate=200, duration=0.5, controller=ctrl)
    assert arm.stops == 1 and arm.commands and not np.any(arm.commands[-1])


def test_two_ctrl_c_50_ms_apart_to_dqlqr_run(tmp_path):
    ur5_folder(tmp_path, length=10.0)
    out = tmp_path / "t.npz"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dqlqr_cli.app", "run", "s.toml", "--rate", "100",
         "--horizon", "10", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True, cwd=tmp_path,
    )  # fmt: skip
    time.sleep(4.0)  # loading (about 1.5 s here), then the loop of 10 s
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    trace = dqlqr.Trace.load(out)
    assert trace.meta["interrupted"].startswith("interrupted by")
    assert 0 < trace.t.size < 1001
    assert trace.meta["safety"]["last_command"] == [0.0] * 6 and trace.meta["safety"]["stop_called"]


@pytest.mark.parametrize("after", [0.3, 1.0])
def test_ctrl_c_early_says_interrupted(after, tmp_path):
    ur5_folder(tmp_path)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dqlqr_cli.app", "run", "s.toml", "--rate", "100"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True, cwd=tmp_path,
    )  # fmt: skip
    time.sleep(after)
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr.startswith("dqlqr: interrupted") and "Traceback" not in stderr, stderr


def test_the_obstacles_closest_distance_is_reported(tmp_path):
    # a floor 0.4 m below the tool's start, avoided: the report's closest distance is the
    # per-cycle distances' smallest (it was always 0)
    extra = (
        '[[obstacles]]\nname = "floor"\nkind = "plane"\npoint = [0.0, 0.0, -0.15]\n'
        "normal = [0.0, 0.0, 1.0]\nmargin = 0.02\n"
    )
    scn = dqlqr.load_scenario(ur5_folder(tmp_path, extra=extra))
    res = live.run(scn, KinematicArm(scn), rate=200, duration=0.2)
    assert res.exit_code == 0, res.interrupted
    d = res.trace.records["distances"]
    assert d.shape[0] == res.trace.t.size and np.all(d > 0.1)
    (floor,) = res.trace.meta["constraints"]["obstacles"]
    assert floor["name"] == "floor" and floor["min_distance"] == pytest.approx(float(d.min()))
    # by a second method: the tool's height above the plane at the recorded q
    from dqlqr import dualquat as dq

    heights = [dq.translation(scn.robot.pose(q))[2] + 0.15 for q in res.trace.q]
    assert floor["min_distance"] == pytest.approx(min(heights), abs=1e-9)


# ---------------------------------------------------------------- issue 34: the wait policy


def test_wait_until_each_policy():
    from dqlqr.live.runner import wait_until

    for wait in ("sleep", "spin", "hybrid"):
        target = time.monotonic() + 0.003
        woke = wait_until(target, wait, 0.001)
        assert woke >= target, wait
    with pytest.raises(InputError, match="wait: expected one of sleep, spin, hybrid, got 'nap'"):
        paper = dqlqr.load_scenario("paper")
        live.run(paper, KinematicArm(paper), rate=100, duration=0.1, wait="nap")


def test_each_wait_gives_the_same_run(ur5):
    # the same law at the same times: Err. within 1% whatever the wait (the clock's noise)
    errors = {}
    for wait in ("sleep", "spin", "hybrid"):
        res = live.run(ur5, KinematicArm(ur5), rate=200, duration=0.5, wait=wait)
        assert res.exit_code == 0 and res.timing["wait"] == wait
        errors[wait] = res.trace.meta["metrics"]["error"]
    for wait in ("sleep", "spin"):
        assert errors[wait] == pytest.approx(errors["hybrid"], rel=0.01), errors


def test_cli_wait_options(tmp_path):
    from cli_runner import run_cli

    ur5_folder(tmp_path)
    code, out, err = run_cli(
        ["run", "s.toml", "--rate", "200", "--duration", "0.1", "--wait", "SPIN", "--json"],
        tmp_path,
    )
    assert code == 0, err
    assert json.loads(out)["timing"]["wait"] == "spin"
    code, _, err = run_cli(["run", "s.toml", "--wait", "nap"], tmp_path)
    assert code == 2 and "--wait: expected one of sleep, spin, hybrid, got 'nap'" in err, err
    code, _, err = run_cli(["run", "s.toml", "--wait", "sleep", "--wait-margin", "0.001"], tmp_path)
    assert code == 2 and "--wait-margin: the hybrid wait's margin" in err, err
    code, _, err = run_cli(["run", "s.toml", "--wait-margin", "2"], tmp_path)
    assert code == 2 and "--wait-margin: expected seconds in [0, 1), got 2" in err, err


# ---------------------------------------------------------------- issue 29: a streamed reference


def circle_sample(robot, t):
    """The circle of :func:`ur5_folder` at ``t``: position, quaternion."""
    from dqlqr import dualquat as dq

    h0 = robot.pose(np.array(UR5_Q0))
    p = dq.translation(h0) + 0.05 * np.array(
        [np.sin(2 * np.pi * t), 1 - np.cos(2 * np.pi * t), 0.0]
    )
    return p, h0[:4] * np.sign(h0[0])


def streamed(tmp_path, upto):
    """The UR5 scenario with a receding horizon (W = 0.2 s, R = 0.05 s) on a stream of the
    circle, and the thread that feeds it at 100 Hz, 0.3 s ahead of the wall clock, up to
    ``upto`` s of the stream's time."""
    import dataclasses
    import threading

    extra = "window = 0.2\nreplan = 0.05\n"
    path = ur5_folder(tmp_path)
    path.write_text(path.read_text().replace('kind = "k"\nk = 20.0\n', 'kind = "lqr"\n' + extra))
    scn = dqlqr.load_scenario(path)
    stream = dqlqr.StreamingReference(keep=80)
    times = np.round(np.arange(0.0, upto + 1e-9, 0.01), 10)
    for t in times[times <= 0.3]:
        stream.append(t, *circle_sample(scn.robot, t))
    start = time.monotonic()
    done = threading.Event()

    def feed():
        for t in times[times > 0.3]:
            while time.monotonic() - start < t - 0.3 and not done.is_set():
                time.sleep(0.002)
            stream.append(t, *circle_sample(scn.robot, t))

    feeder = threading.Thread(target=feed, daemon=True)
    return dataclasses.replace(scn, trajectory=stream), feeder, done


def test_a_streamed_reference_as_it_arrives(tmp_path):
    scn, feeder, done = streamed(tmp_path, upto=2.0)
    feeder.start()
    arm = KinematicArm(scn)
    try:
        res = live.run(scn, arm, rate=100, duration=0.6)
    finally:
        done.set()
    assert res.exit_code == 0, res.interrupted
    assert res.trace.meta["controller"]["replans"] >= 10
    # the reference the loop used, against the circle's own spline (the CSV of it, sampled
    # whole): the stream's end condition moves it a little near the newest sample only
    whole = dqlqr.load_scenario(tmp_path / "s.toml").trajectory
    h_d, _ = whole.sample(res.trace.t)
    side = np.sign(np.dot(res.trace.h_d[0], h_d[0]))  # the run's reference sign, either way
    off = np.abs(res.trace.h_d - side * h_d).max(axis=1)
    # within 1e-6 where the stream was well ahead of the loop; a cycle that found the feeder
    # lagging (this machine's load) near the newest sample, within the end condition's 1e-3
    assert np.mean(off < 1e-6) > 0.9 and off.max() < 1e-3, off
    assert np.dot(res.trace.h_d[0], res.trace.h[0]) > 0  # on the start pose's side
    assert res.trace.meta["metrics"]["error"] > 0 and arm.stops == 1


def test_a_stream_that_falls_behind_stops_the_arm(tmp_path):
    scn, feeder, done = streamed(tmp_path, upto=0.5)  # the window past 0.5 s never arrives
    feeder.start()
    arm = KinematicArm(scn)
    out = tmp_path / "t.npz"
    try:
        res = live.run(scn, arm, rate=100, duration=1.0, out=out)
    finally:
        done.set()
    trace = assert_stopped_safely(arm, res, out, 1, "the controller raised TrajectoryError")
    assert "stream has samples for [" in res.interrupted and "not arrived yet" in res.interrupted
    assert 0.2 < trace.t[-1] < 0.5


def brake_fault_arm(scenario, **options):
    """For ``--arm brakefault``: its stop() raises."""
    return Raising(scenario, "stop", RuntimeError("brake fault"))


def test_cli_a_stop_that_raises_is_a_failure(tmp_path, monkeypatch):
    from cli_runner import run_cli

    monkeypatch.setitem(ARMS, "brakefault", "test_live:brake_fault_arm")
    ur5_folder(tmp_path)
    code, out, err = run_cli(
        ["run", "s.toml", "--rate", "100", "--duration", "0.1", "--arm", "brakefault",
         "--out", "t.npz"],
        tmp_path,
    )  # fmt: skip
    assert code == 1 and out == "", err
    assert err.startswith("dqlqr: error: the arm's stop() raised RuntimeError: brake fault; wrote")
    trace = dqlqr.Trace.load(tmp_path / "t.npz")
    assert trace.meta["safety"]["commanded_zero"] and not trace.meta["safety"]["stop_called"]


def test_the_rate_law_on_a_clock_of_another_period(paper):
    """The rate-penalised LQR (W = 1e-5) planned at the scenario's 1 ms, played live at 500 Hz:
    its command moves by the clock's period times w a cycle (``play_on_clock``), so the run is
    the offline run planned and played at 2 ms (Err. and Vel. within 1%; with the schedule's
    1 ms as tau, the command moved half as fast: Err. 4.0% off; with it 0.19%)."""
    scn = paper.with_overrides(rate_weight=1e-5, horizon=1.0)
    res = live.run(scn, live.make_arm("sim", scn), rate=500, duration=1.0)
    assert res.exit_code == 0, res.interrupted
    base = scn.with_overrides(step=0.002).simulate().meta["metrics"]
    got = res.trace.meta["metrics"]
    tol = 0.01 if res.timing["skipped"] <= 5 else 0.05
    assert abs(got["error"] / base["error"] - 1) < tol, res.timing
    assert abs(got["velocity"] / base["velocity"] - 1) < tol, res.timing
