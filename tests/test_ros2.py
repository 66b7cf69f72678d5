"""The ROS 2 arm (dqlqr.live.ros2): the wire checked by rosbags' ROS 2 typestores, the [ros2]
table, and `dqlqr run --arm ros2` against a ros2_control-style arm in another process over DDS
on loopback (tests/ros2_peer.py), each DDS test on a domain of its own drawn at random."""

from __future__ import annotations

import json
import os
import random
import select
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
rosbags_typesys = pytest.importorskip("rosbags.typesys")

import dqlqr  # noqa: E402
from dqlqr.errors import InputError, RunError, ScenarioError  # noqa: E402
from dqlqr.live import ros2  # noqa: E402

HERE = Path(__file__).resolve().parent
PEER = HERE / "ros2_peer.py"
STORES = {"humble": "ROS2_HUMBLE", "jazzy": "ROS2_JAZZY"}
URDF_JOINTS = [f"joint_{i}" for i in range(1, 7)]
THETA0 = [0.0, 0.0, -np.pi / 2, 0.0, np.pi / 2, 0.0]
#: DDS on the loopback interface only: no packet leaves the machine
LOOPBACK = (
    '<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
    "</General></Domain></CycloneDDS>"
)
#: one domain per DDS test of this run, drawn at random: other runs on this machine do not
#: cross-talk with ours (nor our tests with each other)
DOMAINS = random.SystemRandom().sample(range(1, 233), 20)


@pytest.fixture
def domain(monkeypatch: pytest.MonkeyPatch) -> int:
    d = DOMAINS.pop()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK)
    return d


def typestore(distro: str) -> Any:
    return rosbags_typesys.get_typestore(getattr(rosbags_typesys.Stores, STORES[distro]))


# --------------------------------------------------------------------------- the wire


def ours_state() -> Any:
    m = ros2.messages()
    return m.JointState(
        header=m.Header(stamp=m.Time(sec=1_766_000_123, nanosec=987_654_321), frame_id="base"),
        name=["joint_3", "joint_1", "gripper"],
        position=[0.25, -1.5, 0.02],
        velocity=[1e-3, 2.5e300, -0.0],
        effort=[3.0],
    )


def ours_command() -> Any:
    m = ros2.messages()
    return m.Float64MultiArray(
        layout=m.MultiArrayLayout(
            dim=[m.MultiArrayDimension(label="joints", size=6, stride=6)], data_offset=2
        ),
        data=[0.5, -0.25, 1e-12, 7.0, -3.5, 0.0],
    )


@pytest.mark.parametrize("distro", STORES)
def test_our_messages_decode_in_rosbags(distro: str) -> None:
    ts = typestore(distro)
    state = ts.deserialize_cdr(ours_state().serialize(), "sensor_msgs/msg/JointState")
    assert (state.header.stamp.sec, state.header.stamp.nanosec) == (1_766_000_123, 987_654_321)
    assert state.header.frame_id == "base"
    assert state.name == ["joint_3", "joint_1", "gripper"]
    assert state.position.tolist() == [0.25, -1.5, 0.02]
    assert state.velocity.tolist() == [1e-3, 2.5e300, -0.0]
    assert state.effort.tolist() == [3.0]
    cmd = ts.deserialize_cdr(ours_command().serialize(), "std_msgs/msg/Float64MultiArray")
    assert [(d.label, d.size, d.stride) for d in cmd.layout.dim] == [("joints", 6, 6)]
    assert cmd.layout.data_offset == 2
    assert cmd.data.tolist() == [0.5, -0.25, 1e-12, 7.0, -3.5, 0.0]
    # the command the arm sends: no layout, the data only
    sent = ts.deserialize_cdr(
        ros2.command_message([1.0, 2.0]).serialize(), "std_msgs/msg/Float64MultiArray"
    )
    assert sent.layout.dim == [] and sent.layout.data_offset == 0
    assert sent.data.tolist() == [1.0, 2.0]


@pytest.mark.parametrize("distro", STORES)
def test_rosbags_messages_decode_in_ours(distro: str) -> None:
    ts = typestore(distro)
    t = ts.types
    state = t["sensor_msgs/msg/JointState"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=-3, nanosec=999_999_999), frame_id="w"
        ),
        name=["a", "bb", ""],
        position=np.array([1.0, -2.0, 3.5]),
        velocity=np.array([]),
        effort=np.array([-1e-300]),
    )
    raw = bytes(ts.serialize_cdr(state, "sensor_msgs/msg/JointState"))
    ours = ros2.messages().JointState.deserialize(raw)
    assert (ours.header.stamp.sec, ours.header.stamp.nanosec) == (-3, 999_999_999)
    assert ours.header.frame_id == "w"
    assert ours.name == ["a", "bb", ""]
    assert ours.position == [1.0, -2.0, 3.5] and ours.velocity == [] and ours.effort == [-1e-300]
    assert ours.serialize() == raw  # the same bytes back
    cmd = t["std_msgs/msg/Float64MultiArray"](
        layout=t["std_msgs/msg/MultiArrayLayout"](
            dim=[
                t["std_msgs/msg/MultiArrayDimension"](label="x", size=2, stride=6),
                t["std_msgs/msg/MultiArrayDimension"](label="y", size=3, stride=3),
            ],
            data_offset=1,
        ),
        data=np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]),
    )
    raw = bytes(ts.serialize_cdr(cmd, "std_msgs/msg/Float64MultiArray"))
    ours = ros2.messages().Float64MultiArray.deserialize(raw)
    assert [(d.label, d.size, d.stride) for d in ours.layout.dim] == [("x", 2, 6), ("y", 3, 3)]
    assert ours.layout.data_offset == 1
    assert ours.data == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
    assert ours.serialize() == raw


@pytest.mark.parametrize("distro", STORES)
def test_type_names_and_fields_are_ros2s(distro: str) -> None:
    """Every type: the DDS name ROS 2 gives it (``pkg::msg::dds_::Name_``) and the fields of
    its .msg, in order, as rosbags has them; ``@final`` (XCDR1: a 4-byte CDR header 00 01)."""
    ts = typestore(distro)
    m = ros2.messages()
    rosname = {
        "Time": "builtin_interfaces/msg/Time",
        "Header": "std_msgs/msg/Header",
        "JointState": "sensor_msgs/msg/JointState",
        "MultiArrayDimension": "std_msgs/msg/MultiArrayDimension",
        "MultiArrayLayout": "std_msgs/msg/MultiArrayLayout",
        "Float64MultiArray": "std_msgs/msg/Float64MultiArray",
    }
    for name, msgtype in rosname.items():
        cls = getattr(m, name)
        pkg, _, base = msgtype.split("/")
        assert cls.__idl_typename__ == f"{pkg}::msg::dds_::{base}_"
        assert list(cls.__dataclass_fields__) == [f for f, _ in ts.fielddefs[msgtype][1]]
    assert ours_state().serialize()[:4] == b"\x00\x01\x00\x00"  # CDR little endian, XCDR1
    for msgtype, digest in ros2.TYPE_HASHES.items():  # ROS 2's type hashes (Humble has none)
        assert digest == ts.hash_rihs01(msgtype)


# --------------------------------------------------------------------------- the [ros2] table


def scenario_file(folder: Path, ros2_table: str) -> Path:
    path = folder / "arm.toml"
    path.write_text(f'[robot]\nname = "comau_smart_six"\n[ros2]\n{ros2_table}\n')
    return path


def test_ros2_table(tmp_path: Path) -> None:
    assert dqlqr.load_scenario("paper").ros2 is None
    scn = dqlqr.load_scenario(scenario_file(tmp_path, ""))
    assert scn.ros2 == ros2.Ros2Settings()
    assert scn.ros2.topics() == ("/joint_states", "/forward_velocity_controller/commands")
    order = ["joint_6", "joint_1", "joint_2", "joint_3", "joint_4", "joint_5"]
    scn = dqlqr.load_scenario(
        scenario_file(
            tmp_path,
            f'joint_states = "my/states"\ncommand = "/c"\njoints = {json.dumps(order)}\n'
            "domain = 7\nstale = 0.25\ntimeout = 1",
        )
    )
    s = scn.ros2
    assert (s.joint_states, s.command, s.joints, s.domain, s.stale, s.timeout) == (
        "/my/states", "/c", tuple(order), 7, 0.25, 1.0,
    )  # fmt: skip
    assert s.domain_id({"ROS_DOMAIN_ID": "9"}) == 7  # the table's wins
    sas = dqlqr.load_scenario(scenario_file(tmp_path, 'convention = "sas"\nprefix = "arm1/"'))
    assert sas.ros2.topics() == ("/arm1/get/joint_states", "/arm1/set/target_joint_velocities")
    assert ros2.dds_topic("/joint_states") == "rt/joint_states"
    default = ros2.Ros2Settings()
    assert default.domain_id({}) == 0 and default.domain_id({"ROS_DOMAIN_ID": "42"}) == 42
    with pytest.raises(InputError, match=r"^ROS_DOMAIN_ID: expected a DDS domain id"):
        default.domain_id({"ROS_DOMAIN_ID": "233"})
    with pytest.raises(InputError, match=r"^ROS_DOMAIN_ID: .*got 'x1'"):
        default.domain_id({"ROS_DOMAIN_ID": "x1"})


@pytest.mark.parametrize(
    ("table", "key", "says"),
    [
        ("stale = 0", "stale", "expected seconds > 0, got 0"),
        ('stale = "1"', "stale", "expected seconds > 0"),
        ("timeout = -1.0", "timeout", "expected seconds > 0"),
        ("domain = 233", "domain", "from 0 to 232, got 233"),
        ("domain = 1.5", "domain", "a whole number"),
        ('joint_states = "/a//b"', "joint_states", "expected a ROS 2 topic name"),
        ('command = "/1x"', "command", "expected a ROS 2 topic name"),
        ('joints = ["joint_1"]', "joints", "missing: joint_2, joint_3"),
        ('joints = ["joint_1", "joint_1", "j2", "joint_3", "joint_4", "joint_5"]', "joints",
         "not joints of the arm: j2; given twice: joint_1; missing: joint_2, joint_6"),
        ('convention = "rcl"', "convention", 'expected "ros2_control" or "sas"'),
        ('convention = "sas"', "prefix", 'missing: convention = "sas" needs'),
        ('convention = "sas"\nprefix = "/a"\ncommand = "/c"', "command", "not used with"),
        ('prefix = "/a"', "prefix", 'only used with convention = "sas"'),
        ("stail = 1", "stail", "unknown key"),
    ],
)  # fmt: skip
def test_bad_ros2_table(tmp_path: Path, table: str, key: str, says: str) -> None:
    path = scenario_file(tmp_path, table)
    with pytest.raises(ScenarioError) as info:
        dqlqr.load_scenario(path)
    assert str(info.value).startswith(f"{path}: [ros2] {key}: "), str(info.value)
    assert says in str(info.value)


def test_bad_ros2_table_exits_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cli_runner import run_cli

    path = scenario_file(tmp_path, "stale = -1")
    code, _out, err = run_cli(["run", str(path), "--arm", "ros2", "--duration", "0.1"], tmp_path)
    assert code == 2
    assert err.startswith(f"dqlqr: error: {path}: [ros2] stale: expected seconds > 0"), err
    monkeypatch.setenv("ROS_DOMAIN_ID", "300")
    code, _out, err = run_cli(["run", "paper", "--arm", "ros2", "--duration", "0.1"], tmp_path)
    assert (code, err) == (
        2,
        "dqlqr: error: ROS_DOMAIN_ID: expected a DDS domain id, a whole number from 0 to 232, "
        "got 300\n",
    )


# --------------------------------------------------------------------------- the arm, in process


class Publisher:
    """Joint states written from this process (another DDS participant) for the arm to read."""

    def __init__(self, domain: int, topic: str = "rt/joint_states") -> None:
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        self.dp = DomainParticipant(domain)
        self.writer = DataWriter(self.dp, Topic(self.dp, topic, ros2.messages().JointState))

    def send(self, names: list[str], position: list[float], stamp: float | None = None) -> None:
        m = ros2.messages()
        when = time.time() if stamp is None else stamp
        header = m.Header(stamp=ros2.stamp_of(when), frame_id="")
        self.writer.write(
            m.JointState(header=header, name=names, position=position, velocity=[], effort=[])
        )


def test_joint_states_by_name(comau: Any, domain: int) -> None:
    pub = Publisher(domain)
    arm = ros2.Ros2Arm(comau, ros2.Ros2Settings(stale=0.5), wait=False)
    names = ["extra", *reversed(URDF_JOINTS)]
    first = time.time()
    pub.send(names, [9.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0], first)
    arm.wait(2.0)
    t, q = arm.read()
    assert t == 0.0 and q.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    now = time.time()
    pub.send(URDF_JOINTS, [0.5, 0.0, 0.0, 0.0, 0.0, -0.5], now)
    deadline = time.monotonic() + 2.0
    while arm.read()[1][0] != 0.5 and time.monotonic() < deadline:
        time.sleep(1e-3)
    t2, q2 = arm.read()
    assert q2.tolist() == [0.5, 0.0, 0.0, 0.0, 0.0, -0.5]
    # the arm's time: the stamps' difference
    assert t2 == ros2.stamp_seconds(ros2.stamp_of(now)) - ros2.stamp_seconds(ros2.stamp_of(first))
    pub.send(URDF_JOINTS, [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0], time.time())
    with pytest.raises(RunError, match=r"has a non-finite position for joint_3$"):
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            arm.read()
    pub.send(["joint_1", "joint_2", "joint_3", "joint_5"], [0.0] * 4, time.time())
    with pytest.raises(RunError, match=r"lack the joints joint_4, joint_6 \(they have"):
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            arm.read()
    assert "rt/joint_states, domain" in arm.where()
    # our reader, as the publisher discovered it: its type hash in its USER_DATA, as ROS 2's
    from cyclonedds.core import Policy

    (seen,) = [pub.writer.get_matched_subscription_data(h)
               for h in pub.writer.get_matched_subscriptions()]  # fmt: skip
    assert seen.type_name == "sensor_msgs::msg::dds_::JointState_"
    assert seen.qos[Policy.Userdata].data == (
        b"typehash=RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e;"
    )


def test_stamps_back_and_sas(comau: Any, domain: int) -> None:
    pub = Publisher(domain, "rt/arm1/get/joint_states")
    order = ["joint_6", *URDF_JOINTS[:5]]
    settings = ros2.Ros2Settings(convention="sas", prefix="/arm1", joints=tuple(order))
    arm = ros2.Ros2Arm(comau, settings, wait=False)
    assert arm.command_topic == "/arm1/set/target_joint_velocities"
    pub.send([], [6.0, 1.0, 2.0, 3.0, 4.0, 5.0])  # SmartArmStack's: no names, joints' order
    arm.wait(2.0)
    assert arm.read()[1].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    pub.send([], [0.0] * 6, time.time() - 10.0)
    with pytest.raises(RunError, match=r"went back in time .* two publishers on the topic"):
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            arm.read()


# --------------------------------------------------------------------------- the live loop


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


def start_peer(
    domain: int, log: Path, state_joints: list[str], command_joints: list[str], *extra: str
) -> subprocess.Popen[str]:
    q0 = dict(zip(URDF_JOINTS, THETA0, strict=True))
    proc = subprocess.Popen(
        [sys.executable, str(PEER), "--domain", str(domain), "--rate", "500",
         "--state-joints", ",".join(state_joints), "--command-joints", ",".join(command_joints),
         "--q0", ",".join(str(q0[j]) for j in state_joints), "--log", str(log), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
    )  # fmt: skip
    assert proc.stdout is not None
    if not select.select([proc.stdout], [], [], 30.0)[0]:  # a peer that hangs fails the test
        proc.kill()
    assert proc.stdout.readline().strip() == "ready", proc.communicate()
    return proc


def stop_peer(proc: subprocess.Popen[str], log: Path) -> Any:
    proc.terminate()
    proc.communicate(timeout=10)
    return np.load(log)


def dqlqr_run(*args: str, cwd: Path) -> tuple[int, str, str]:
    """``dqlqr run ARGS`` in this process: ``(exit code, stdout, stderr)``."""
    from cli_runner import run_cli

    return run_cli(["run", *args], cwd)


def test_tracks_as_the_sim_arm(comau: Any, domain: int, tmp_path: Path) -> None:
    """States in another joint order (with an extra joint), commands in a third: the run's
    error within 5% of the simulated arm's at 500 Hz; every command the peer got is the one
    the trace holds, within the velocity limits; the last ones zero."""
    command_order = ["joint_4", "joint_5", "joint_6", "joint_1", "joint_2", "joint_3"]
    path = scenario_file(tmp_path, f"joints = {json.dumps(command_order)}")
    log = tmp_path / "peer.npz"
    peer = start_peer(domain, log, [*reversed(URDF_JOINTS)], command_order)
    try:
        code, out, err = dqlqr_run(str(path), "--arm", "ros2", "--rate", "500", "--duration",
                                   "1", "--json", "--out", str(tmp_path / "ros2.npz"),
                                   cwd=tmp_path)  # fmt: skip
    finally:
        got = stop_peer(peer, log)
    assert code == 0, err
    code, sim, err = dqlqr_run("paper", "--arm", "sim", "--rate", "500", "--duration", "1",
                               "--json", cwd=tmp_path)  # fmt: skip
    assert code == 0, err
    err_ros2 = json.loads(out)["metrics"]["error"]
    err_sim = json.loads(sim)["metrics"]["error"]
    assert abs(err_ros2 - err_sim) <= 0.05 * err_sim, (err_ros2, err_sim)
    trace = dqlqr.Trace.load(tmp_path / "ros2.npz")
    assert trace.q[0].tolist() == THETA0  # read by name, as the peer started
    perm = [URDF_JOINTS.index(j) for j in command_order]
    commands = got["commands"]
    n = trace.t.size
    assert commands.shape == (n + 1 + ros2.ZERO_REPEATS, 6)  # each cycle's, zero, the stop's
    np.testing.assert_array_equal(commands[:n], trace.qdot[:, perm])
    assert np.all(np.abs(commands) <= comau.velocity_limits[perm])
    assert np.all(commands[n:] == 0.0)
    assert trace.meta["safety"]["last_command"] == [0.0] * 6
    assert trace.meta["safety"]["stop_called"], trace.meta["safety"]  # and acknowledged
    # the arm's time is the stamps': never back, the same when no new state came in a period;
    # the last one a second after the first, less the link's latency (20 ms at most measured)
    assert np.all(np.diff(trace.t) >= 0) and trace.t[-1] == pytest.approx(1.0, abs=0.05)


def test_joint_states_that_stop(domain: int, tmp_path: Path) -> None:
    log = tmp_path / "peer.npz"
    peer = start_peer(domain, log, [*reversed(URDF_JOINTS)], URDF_JOINTS, "--stop-after", "0.3")
    try:
        code, _out, err = dqlqr_run("paper", "--arm", "ros2", "--rate", "500",
                                    "--duration", "1", "--out", str(tmp_path / "t.npz"),
                                    cwd=tmp_path)  # fmt: skip
    finally:
        got = stop_peer(peer, log)
    assert code == 1, err
    assert err.startswith(
        "dqlqr: error: the arm's read() raised RunError: the joint states on /joint_states "
        f"(DDS topic rt/joint_states, domain {domain}) stopped: the newest is "
    ), err
    trace = dqlqr.Trace.load(tmp_path / "t.npz")
    assert "stopped" in trace.meta["interrupted"]
    # the last state came 0.3 s after the first command (its stamp the last time); the arm
    # read it again until it was stale = 0.1 s old on the loop's clock, then stopped: the
    # window is 0.1 s less the age it was first read at (a period or two; five under load)
    assert 0.29 <= trace.t[-1] <= 0.35, trace.t[-1]
    same = np.flatnonzero(trace.t == trace.t[-1])
    window = trace.records["period_ns"][same[1:]].sum() * 1e-9
    assert 0.1 - 5 * 0.002 <= window <= 0.1, window
    assert np.all(got["commands"][-(1 + ros2.ZERO_REPEATS) :] == 0.0)
    assert np.any(got["commands"][-(2 + ros2.ZERO_REPEATS)] != 0.0)
    assert trace.meta["safety"]["last_command"] == [0.0] * 6
    assert trace.meta["safety"]["stop_called"], trace.meta["safety"]


def test_no_publisher(domain: int, tmp_path: Path) -> None:
    """No joint state: the arm gives up after ``timeout`` (1 s here; 3 s by default), sends
    nothing, and says where it listened."""
    log = tmp_path / "peer.npz"
    listener = start_peer(domain, log, URDF_JOINTS, URDF_JOINTS, "--no-states")
    path = scenario_file(tmp_path, "timeout = 1")
    try:
        start = time.monotonic()
        code, _out, err = dqlqr_run(str(path), "--arm", "ros2", "--duration", "1", cwd=tmp_path)
        took = time.monotonic() - start
    finally:
        got = stop_peer(listener, log)
    assert code == 1
    assert err == (
        "dqlqr: error: no joint state on /joint_states (DDS topic rt/joint_states, domain "
        f"{domain}) within 1 s: is the robot's driver running (joint_state_broadcaster), on "
        "this ROS_DOMAIN_ID, reachable (CYCLONEDDS_URI: the network interface)?\n"
    )
    assert 1.0 <= took < 2.5
    assert got["commands"].shape == (0, 6)  # not one command


WITHOUT = """
import json, sys
class Hide:
    def find_spec(self, name, path=None, target=None):
        if name == "cyclonedds" or name.startswith("cyclonedds."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Hide())
from typer.testing import CliRunner
from dqlqr_cli.app import app
codes = {}
for args in json.loads(sys.argv[1]):
    r = CliRunner().invoke(app, args)
    codes[" ".join(args)] = [r.exit_code, r.stderr[-300:]]
codes["imported"] = sorted(m for m in sys.modules if m.startswith("cyclonedds"))
print(json.dumps(codes))
"""


def test_without_cyclonedds(tmp_path: Path) -> None:
    commands = [
        ["--help"],
        ["robots", "--json"],
        ["simulate", "--horizon", "0.05", "--json"],
        ["run", "paper", "--arm", "sim", "--rate", "100", "--duration", "0.05", "--json"],
        ["run", "--help"],
        ["run", "paper", "--arm", "ros2", "--duration", "0.05"],
    ]
    proc = subprocess.run(
        [sys.executable, "-c", WITHOUT, json.dumps(commands)],
        capture_output=True, text=True, env=env(), cwd=tmp_path, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    codes = json.loads(proc.stdout.splitlines()[-1])
    assert codes.pop("imported") == []
    ros = codes.pop("run paper --arm ros2 --duration 0.05")
    assert all(code == 0 for code, _err in codes.values()), codes
    assert ros[0] == 2
    assert "--arm ros2 needs the cyclonedds package" in ros[1]
    assert "pip install dqlqr[ros2]" in ros[1]
