r"""The ROS 2 arm (``--arm ros2``): joint states in, joint velocities out, over DDS without ROS.

A ROS 2 robot behind ros2_control's forward command controller on the velocity interface (or
DQ Robotics' SmartArmStack) is reached with the ROS 2 wire format over DDS, through the
``cyclonedds`` package from PyPI (``pip install dqlqr[ros2]``; imported only here, and only
when an arm is made): no ROS installation, no rclpy.

- **Topics.** A ROS 2 topic ``/a/b`` is the DDS topic ``rt/a/b``. By default the arm reads
  ``sensor_msgs/JointState`` on ``/joint_states`` (ros2_control's ``joint_state_broadcaster``)
  and writes ``std_msgs/Float64MultiArray`` on ``/forward_velocity_controller/commands`` (the
  forward command controller: one velocity per joint, in its ``joints`` order). With
  ``convention = "sas"``: ``<prefix>/get/joint_states`` and
  ``<prefix>/set/target_joint_velocities``, the same two types.
- **Types.** ROS 2's DDS names (``sensor_msgs::msg::dds_::JointState_``, ...), ``@final``
  structs: plain CDR (XCDR1), the encoding ROS 2's middleware uses. Checked from outside by
  ``rosbags``' ROS 2 Humble and Jazzy typestores (``tests/test_ros2.py``).
- **QoS.** The commands: reliable, volatile, keep last 1 (ros2_control's controllers subscribe
  reliable; keep last 1 never queues an old command behind a new one). The joint states:
  best effort, keep last 1 (a best-effort reader matches reliable and best-effort publishers;
  only the newest state is of use). Both endpoints carry their type's ROS 2 type hash
  (:data:`TYPE_HASHES`) in their USER_DATA, as ROS 2 Iron and later expect.
- **Joint states by name.** Each message's ``name`` list maps its positions to the URDF's
  joints (any order, extra joints ignored; a missing joint is an error naming it). A message
  with no names at all (SmartArmStack's) is taken in the ``joints`` order, and must have
  exactly that many positions.
- **The arm's time** is the message stamp, in seconds from the stamp of the first state
  :meth:`Ros2Arm.read` returns.

Safety, the arm's own part (the runner adds the rest: the velocity bound, the clock checks,
zero and :meth:`~Ros2Arm.stop` on every way out):

- Made, the arm waits for a first joint state (``timeout`` s; the error names the topic and the
  domain) before the runner may command anything.
- **Stale.** A state's age is how far its stamp lags this computer's monotonic clock, less the
  smallest lag seen (the transport's own latency): ``age = now - stamp - min_i(taken_i -
  stamp_i)``. :meth:`~Ros2Arm.read` raises once the newest state is older than ``stale``
  (publisher gone, link down, or stamps that stopped), so the runner stops the arm. A stamp
  that goes back (two publishers on one topic) raises too.
- :meth:`~Ros2Arm.stop` publishes the zero command :data:`ZERO_REPEATS` times and waits for the
  subscribers' acknowledgements (a lossy link still gets one); it raises, for the runner to
  report, if they do not come or nobody subscribes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import time
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError, MissingExtra, RunError

Array = NDArray[np.float64]

#: ``convention``: ros2_control's topics (``joint_states``, ``command``) or SmartArmStack's.
CONVENTIONS: tuple[str, ...] = ("ros2_control", "sas")

#: The keys of a scenario's ``[ros2]`` table.
KEYS: tuple[str, ...] = (
    "joint_states",
    "command",
    "joints",
    "domain",
    "stale",
    "timeout",
    "convention",
    "prefix",
)

#: How many times :meth:`Ros2Arm.stop` publishes the zero command.
ZERO_REPEATS = 3

#: How long :meth:`Ros2Arm.stop` waits for the zero command's acknowledgements, ns (Cyclone
#: DDS asks a reliable reader for its acknowledgement by a heartbeat about every 0.1 s: 0.15
#: to 0.17 s measured on loopback).
ACK_TIMEOUT_NS = 1_000_000_000

#: The time between two of :meth:`Ros2Arm.stop`'s zero commands, s (a burst lost on a lossy
#: link does not take them all).
ZERO_SPACING = 0.005

#: DDS domain ids that map to valid ports (the DDS default port mapping: 0 to 232).
MAX_DOMAIN = 232

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


@dataclass(frozen=True)
class Ros2Settings:
    """The ``[ros2]`` table of a scenario (module docstring).

    Attributes
    ----------
    joint_states, command
        ROS 2 topic names (ros2_control's convention).
    joints
        The command's joint order (the forward command controller's ``joints``), or None for
        the URDF's.
    domain
        The DDS domain (``ROS_DOMAIN_ID``), or None: the environment's ``ROS_DOMAIN_ID``, else 0.
    stale
        Seconds: a joint state older than this stops the arm.
    timeout
        Seconds to wait for the first joint state.
    convention, prefix
        ``"ros2_control"``, or ``"sas"`` with the SmartArmStack ``prefix``.
    """

    joint_states: str = "/joint_states"
    command: str = "/forward_velocity_controller/commands"
    joints: tuple[str, ...] | None = None
    domain: int | None = None
    stale: float = 0.1
    timeout: float = 3.0
    convention: str = "ros2_control"
    prefix: str = ""

    @classmethod
    def from_table(cls, table: Mapping[str, Any], joint_names: Sequence[str]) -> Ros2Settings:
        """The settings of a ``[ros2]`` table, checked against the arm's URDF ``joint_names``.

        Raises
        ------
        InputError
            ``key: reason``, the key of the table that is wrong and what was expected.
        """
        for key in table:
            if key not in KEYS:
                raise InputError.about(
                    key, f"unknown key, expected one of {', '.join(KEYS)}", value=key
                )
        convention = table.get("convention", "ros2_control")
        if convention not in CONVENTIONS:
            raise InputError.about(
                "convention",
                f'expected "ros2_control" or "sas", got {convention!r}',
                value=convention,
                expected="ros2_control, sas",
            )
        fields: dict[str, Any] = {"convention": convention}
        if convention == "sas":
            for key in ("joint_states", "command"):
                if key in table:
                    raise InputError.about(
                        key,
                        'not used with convention = "sas" (its topics are <prefix>/get/'
                        "joint_states and <prefix>/set/target_joint_velocities); set prefix",
                        value=table[key],
                    )
            if "prefix" not in table:
                raise InputError.about(
                    "prefix",
                    'missing: convention = "sas" needs the SmartArmStack topic prefix '
                    '(e.g. prefix = "/arm1")',
                )
            fields["prefix"] = "/" + topic_name("prefix", table["prefix"]).strip("/")
        elif "prefix" in table:
            raise InputError.about(
                "prefix", 'only used with convention = "sas"', value=table["prefix"]
            )
        for key in ("joint_states", "command"):
            if key in table:
                fields[key] = topic_name(key, table[key])
        if "joints" in table:
            fields["joints"] = joint_order(table["joints"], joint_names)
        if "domain" in table:
            fields["domain"] = domain_id("domain", table["domain"])
        for key in ("stale", "timeout"):
            if key in table:
                value = table[key]
                ok = isinstance(value, int | float) and not isinstance(value, bool)
                if not (ok and math.isfinite(value) and value > 0):
                    raise InputError.about(
                        key, f"expected seconds > 0, got {value!r}", value=value, expected="> 0"
                    )
                fields[key] = float(value)
        return cls(**fields)

    def describe(self) -> dict[str, Any]:
        """A JSON-able summary (``Scenario.describe``)."""
        out = dataclasses.asdict(self)
        out["joints"] = None if self.joints is None else list(self.joints)
        return out

    def topics(self) -> tuple[str, str]:
        """The ROS 2 topics ``(joint states, command)`` of the convention."""
        if self.convention == "sas":
            return f"{self.prefix}/get/joint_states", f"{self.prefix}/set/target_joint_velocities"
        return self.joint_states, self.command

    def domain_id(self, environ: Mapping[str, str] | None = None) -> int:
        """The DDS domain: ``domain``, else ``ROS_DOMAIN_ID`` of ``environ`` (default:
        ``os.environ``), else 0. An invalid ``ROS_DOMAIN_ID`` is an :class:`InputError`."""
        if self.domain is not None:
            return self.domain
        text = (os.environ if environ is None else environ).get("ROS_DOMAIN_ID", "").strip()
        if not text:
            return 0
        return domain_id("ROS_DOMAIN_ID", int(text) if text.isdigit() else text)


def topic_name(key: str, value: Any) -> str:
    """A ROS 2 topic name, absolute (a relative one is taken from the root namespace)."""
    if not isinstance(value, str) or not _NAME.fullmatch(value.strip("/") or "-"):
        raise InputError.about(
            key,
            "expected a ROS 2 topic name such as /joint_states (letters, digits, underscores "
            f"between slashes, no empty part), got {value!r}",
            value=value,
            expected="a ROS 2 topic name",
        )
    return "/" + value.strip("/")


def dds_topic(name: str) -> str:
    """The DDS topic of the ROS 2 topic ``name``: ``/a/b`` -> ``rt/a/b``."""
    return "rt/" + name.strip("/")


def joint_order(value: Any, joint_names: Sequence[str]) -> tuple[str, ...]:
    """``joints``: every joint of the URDF once, in the order the command controller has them."""
    names = list(joint_names)
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        raise InputError.about(
            "joints", f"expected a list of joint names, got {value!r}", value=value
        )
    unknown = [x for x in value if x not in names]
    twice = sorted({x for x in value if value.count(x) > 1})
    missing = [x for x in names if x not in value]
    if unknown or twice or missing:
        parts = []
        if unknown:
            parts.append(f"not joints of the arm: {', '.join(unknown)}")
        if twice:
            parts.append(f"given twice: {', '.join(twice)}")
        if missing:
            parts.append(f"missing: {', '.join(missing)}")
        raise InputError.about(
            "joints",
            f"expected each of the arm's joints once ({', '.join(names)}); {'; '.join(parts)}",
            value=value,
            expected=", ".join(names),
        )
    return tuple(value)


def domain_id(key: str, value: Any) -> int:
    """A DDS domain id, a whole number from 0 to :data:`MAX_DOMAIN`."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_DOMAIN:
        raise InputError.about(
            key,
            f"expected a DDS domain id, a whole number from 0 to {MAX_DOMAIN}, got {value!r}",
            value=value,
            expected=f"0 to {MAX_DOMAIN}",
        )
    return value


def dds() -> Any:
    """The ``cyclonedds`` package, or :class:`MissingExtra` saying how to install it."""
    try:
        import cyclonedds.core
        import cyclonedds.domain
        import cyclonedds.pub
        import cyclonedds.sub
        import cyclonedds.topic
    except ImportError:
        raise MissingExtra(
            "--arm ros2 needs the cyclonedds package (DDS, the ROS 2 transport): "
            "pip install dqlqr[ros2]",
            key="arm",
            value="ros2",
        ) from None
    return cyclonedds


@functools.cache
def messages() -> SimpleNamespace:
    """The ROS 2 message types the arm uses, as ``cyclonedds`` IDL structs with ROS 2's DDS
    names, ``@final`` (XCDR1): ``Time``, ``Header``, ``JointState``, ``MultiArrayDimension``,
    ``MultiArrayLayout``, ``Float64MultiArray``. Field names, types and order are those of the
    ``.msg`` files (``builtin_interfaces``, ``std_msgs``, ``sensor_msgs``)."""
    dds()
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.annotations import final
    from cyclonedds.idl.types import float64, int32, uint32
    from cyclonedds.idl.types import sequence as sequence_of

    sequence: Any = sequence_of  # indexed as a type: sequence[float64]

    def struct(package: str, name: str, fields: dict[str, Any]) -> Any:
        # built with the field types as objects: this module's annotations are strings
        # (``from __future__ import annotations``), which cyclonedds resolves in the module
        cls = types.new_class(
            name,
            (IdlStruct,),
            {"typename": f"{package}::msg::dds_::{name}_"},
            lambda ns: ns.update(__annotations__=fields, __module__=__name__),
        )
        return final(dataclass(cls))

    Time = struct("builtin_interfaces", "Time", {"sec": int32, "nanosec": uint32})
    Header = struct("std_msgs", "Header", {"stamp": Time, "frame_id": str})
    JointState = struct(
        "sensor_msgs",
        "JointState",
        {
            "header": Header,
            "name": sequence[str],
            "position": sequence[float64],
            "velocity": sequence[float64],
            "effort": sequence[float64],
        },
    )
    MultiArrayDimension = struct(
        "std_msgs", "MultiArrayDimension", {"label": str, "size": uint32, "stride": uint32}
    )
    MultiArrayLayout = struct(
        "std_msgs",
        "MultiArrayLayout",
        {"dim": sequence[MultiArrayDimension], "data_offset": uint32},
    )
    Float64MultiArray = struct(
        "std_msgs", "Float64MultiArray", {"layout": MultiArrayLayout, "data": sequence[float64]}
    )
    return SimpleNamespace(
        Time=Time,
        Header=Header,
        JointState=JointState,
        MultiArrayDimension=MultiArrayDimension,
        MultiArrayLayout=MultiArrayLayout,
        Float64MultiArray=Float64MultiArray,
    )


def stamp_seconds(stamp: Any) -> float:
    """A ``builtin_interfaces/Time`` in seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def stamp_of(seconds: float) -> Any:
    """The ``builtin_interfaces/Time`` of ``seconds`` (since the epoch, as ROS 2 stamps)."""
    sec = math.floor(seconds)
    nanosec = min(round((seconds - sec) * 1e9), 999_999_999)
    return messages().Time(sec=int(sec), nanosec=int(nanosec))


def command_message(values: Sequence[float]) -> Any:
    """The ``std_msgs/Float64MultiArray`` of a command: no layout (as the forward command
    controller reads it: ``data`` only, one value per joint)."""
    m = messages()
    return m.Float64MultiArray(
        layout=m.MultiArrayLayout(dim=[], data_offset=0), data=[float(v) for v in values]
    )


#: The ROS 2 type hashes (REP 2016, ``RIHS01``) of the two topic types, as ROS 2 Iron and later
#: compute them (the same in every distribution since; checked against rosbags' in
#: tests/test_ros2.py). Each endpoint carries its type's in its USER_DATA, ``typehash=...;``,
#: as ``rmw_cyclonedds_cpp`` puts it there.
TYPE_HASHES: dict[str, str] = {
    "sensor_msgs/msg/JointState": (
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
    ),
    "std_msgs/msg/Float64MultiArray": (
        "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
    ),
}


def user_data(msgtype: str) -> bytes:
    """An endpoint's USER_DATA: ``typehash=RIHS01_...;`` of ``msgtype``."""
    return f"typehash={TYPE_HASHES[msgtype]};".encode()


def state_qos() -> Any:
    """The joint states' reader QoS: best effort, keep last 1 (module docstring)."""
    from cyclonedds.core import Policy
    from cyclonedds.qos import Qos

    return Qos(
        Policy.Reliability.BestEffort,
        Policy.History.KeepLast(1),
        Policy.Durability.Volatile,
        Policy.Userdata(user_data("sensor_msgs/msg/JointState")),
    )


def command_qos() -> Any:
    """The commands' writer QoS: reliable, volatile, keep last 1 (module docstring)."""
    from cyclonedds.core import Policy
    from cyclonedds.qos import Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.History.KeepLast(1),
        Policy.Durability.Volatile,
        Policy.Userdata(user_data("std_msgs/msg/Float64MultiArray")),
    )


class Ros2Arm:
    """A ROS 2 arm over DDS (module docstring): :meth:`read`, :meth:`command`, :meth:`stop`.

    Parameters
    ----------
    robot
        The arm's model: its URDF joint names and order (each joint of one coordinate).
    settings
        The ``[ros2]`` table.
    clock
        The monotonic clock the states' age is measured on.
    environ
        Where ``ROS_DOMAIN_ID`` is read (default ``os.environ``).

    Making one waits for the first joint state (:meth:`wait`), unless ``wait=False``.
    """

    def __init__(
        self,
        robot: Any,
        settings: Ros2Settings | None = None,
        *,
        wait: bool = True,
        clock: Any = time.monotonic,
        environ: Mapping[str, str] | None = None,
    ) -> None:
        self.robot = robot
        self.settings = Ros2Settings() if settings is None else settings
        self.clock = clock
        names = robot.joint_names
        if len(names) != robot.nv:
            raise InputError.about(
                "arm",
                f"--arm ros2 drives arms whose joints each have one velocity; {robot.name!r} "
                f"has {len(names)} joints and {robot.nv} velocities",
                value="ros2",
            )
        self.joints: tuple[str, ...] = tuple(names)
        order = self.settings.joints or self.joints
        self.command_joints: tuple[str, ...] = tuple(order)
        # command value j is the URDF joint at index _to_command[j]
        self._to_command = np.array([self.joints.index(n) for n in order], dtype=np.intp)
        self.state_topic, self.command_topic = self.settings.topics()
        self.domain = self.settings.domain_id(environ)
        cdds = dds()
        m = messages()
        self._participant = cdds.domain.DomainParticipant(self.domain)
        state = cdds.topic.Topic(self._participant, dds_topic(self.state_topic), m.JointState)
        cmd = cdds.topic.Topic(
            self._participant, dds_topic(self.command_topic), m.Float64MultiArray
        )
        self._reader = cdds.sub.DataReader(self._participant, state, qos=state_qos())
        self._writer = cdds.pub.DataWriter(self._participant, cmd, qos=command_qos())
        self._message = command_message([0.0] * robot.nv)
        self._names: list[str] | None = None
        self._index: NDArray[np.intp] = np.arange(robot.nv)
        self._stamp: float | None = None  # newest stamp taken
        self._q: Array | None = None
        self._offset = math.inf  # min over states of (taken on our clock - stamp)
        self._t0: float | None = None  # stamp of the first state read() returned
        self.stopped = False
        self.acked = False
        if wait:
            self.wait()

    def where(self) -> str:
        """``/joint_states (DDS topic rt/joint_states, domain 0)``: for messages."""
        return f"{self.state_topic} (DDS topic {dds_topic(self.state_topic)}, domain {self.domain})"

    def wait(self, timeout: float | None = None) -> None:
        """Wait up to ``timeout`` s (default the settings') for a first joint state.

        Raises
        ------
        RunError
            No joint state came (naming the topic and the domain), or it lacks a joint.
        """
        limit = self.settings.timeout if timeout is None else timeout
        end = self.clock() + limit
        while not self._take():
            if self.clock() >= end:
                raise RunError(
                    f"no joint state on {self.where()} within {limit:g} s: is the robot's "
                    "driver running (joint_state_broadcaster), on this ROS_DOMAIN_ID, reachable "
                    "(CYCLONEDDS_URI: the network interface)?",
                    key="joint_states",
                    value=self.state_topic,
                )
            time.sleep(1e-3)

    def _take(self) -> bool:
        """Take the newest joint state, if one came; whether one did."""
        samples = self._reader.take(N=1)
        if not samples:
            return False
        msg = samples[-1]
        if not hasattr(msg, "position"):  # an InvalidSample: a writer disposed or gone
            return False
        now = self.clock()
        stamp = stamp_seconds(msg.header.stamp)
        if self._stamp is not None and stamp < self._stamp:
            raise RunError(
                f"the joint states on {self.where()} went back in time ({stamp:.9f} s after "
                f"{self._stamp:.9f} s): two publishers on the topic?",
                key="joint_states",
                value=self.state_topic,
            )
        self._q = self._positions(msg)
        self._stamp = stamp
        self._offset = min(self._offset, now - stamp)
        return True

    def _positions(self, msg: Any) -> Array:
        """The URDF-ordered ``q`` of a JointState (module docstring: by name)."""
        names = msg.name
        position = msg.position
        if not names:
            if len(position) != len(self.command_joints):
                raise RunError(
                    f"a joint state on {self.where()} has no joint names and "
                    f"{len(position)} positions; expected {len(self.command_joints)} "
                    f"(the joints {', '.join(self.command_joints)} in that order)",
                    key="joint_states",
                )
            angles = np.empty(len(self.joints))
            angles[self._to_command] = position
            return self.robot.configuration(angles)
        if names != self._names:
            if len(position) != len(names):
                raise RunError(
                    f"a joint state on {self.where()} has {len(names)} names and "
                    f"{len(position)} positions",
                    key="joint_states",
                )
            missing = [j for j in self.joints if j not in names]
            if missing:
                raise RunError(
                    f"the joint states on {self.where()} lack the joint"
                    f"{'s' if len(missing) > 1 else ''} {', '.join(missing)} (they have "
                    f"{', '.join(names)})",
                    key="joint_states",
                    value=missing,
                )
            self._index = np.array([names.index(j) for j in self.joints], dtype=np.intp)
            self._names = list(names)
        angles = np.asarray(position, dtype=np.float64)[self._index]
        if not math.isfinite(sum(angles.tolist())):
            bad = [
                j for j, a in zip(self.joints, angles.tolist(), strict=True) if not math.isfinite(a)
            ]
            raise RunError(
                f"a joint state on {self.where()} has a non-finite position for {', '.join(bad)}",
                key="joint_states",
                value=bad,
            )
        if self.robot.nq == self.robot.nv:
            return angles
        return self.robot.configuration(angles)

    def read(self) -> tuple[float, Array]:
        """The newest joint state: ``(stamp - first stamp, q)``.

        Raises
        ------
        RunError
            The newest state is older than ``stale`` (naming the topic), or went back in time.
        """
        self._take()
        if self._q is None or self._stamp is None:
            raise RunError(f"no joint state yet on {self.where()}", key="joint_states")
        age = self.clock() - self._stamp - self._offset
        if age > self.settings.stale:
            raise RunError(
                f"the joint states on {self.where()} stopped: the newest is {age:.3f} s old "
                f"(stale = {self.settings.stale:g} s; or its stamps do not advance)",
                key="joint_states",
                value=self.state_topic,
            )
        if self._t0 is None:
            self._t0 = self._stamp
        return self._stamp - self._t0, self._q.copy()

    def command(self, qdot: Array) -> None:
        """Publish ``qdot`` (nv, URDF order) in the command's joint order."""
        self._message.data = np.asarray(qdot, dtype=np.float64)[self._to_command].tolist()
        self._writer.write(self._message)

    def stop(self) -> None:
        """Publish zero :data:`ZERO_REPEATS` times, :data:`ZERO_SPACING` s apart, and wait
        (:data:`ACK_TIMEOUT_NS`) for the subscribers' acknowledgements.

        Raises
        ------
        RunError
            The command topic's subscribers did not acknowledge the zero in time, or it has
            none (the zero was published all the same: the runner reports this).
        """
        zero = command_message([0.0] * len(self.command_joints))
        for i in range(ZERO_REPEATS):
            if i:
                time.sleep(ZERO_SPACING)
            self._writer.write(zero)
        self.stopped = True
        try:
            self.acked = bool(self._writer.wait_for_acks(ACK_TIMEOUT_NS))
        except Exception:  # cyclonedds 11.0.1 raises AttributeError for its own timeout code
            self.acked = False
        count = self.subscribers()
        if not self.acked or count == 0:
            why = (
                "no subscriber has the command topic (no controller got any command)"
                if count == 0
                else f"its {count} subscriber(s) did not acknowledge it within "
                f"{ACK_TIMEOUT_NS * 1e-9:g} s"
            )
            raise RunError(
                f"the zero command was published {ZERO_REPEATS} times on {self.command_topic} "
                f"(domain {self.domain}), but {why}",
                key="command",
                value=self.command_topic,
            )

    def subscribers(self) -> int:
        """How many subscribers the command topic has (a controller listening)."""
        return int(self._writer.get_publication_matched_status().current_count)


def live_arm(scenario: Any, **options: Any) -> Ros2Arm:
    """The :data:`dqlqr.live.arm.ARMS` factory of ``--arm ros2``: the scenario's ``[ros2]``
    table (the defaults without one), waiting for the first joint state; ``options``
    (``clock``, ``environ``) to :class:`Ros2Arm` (``duration`` is not needed)."""
    options.pop("duration", None)
    return Ros2Arm(scenario.robot, getattr(scenario, "ros2", None), **options)


__all__ = [
    "CONVENTIONS",
    "KEYS",
    "TYPE_HASHES",
    "ZERO_REPEATS",
    "Ros2Arm",
    "Ros2Settings",
    "command_message",
    "dds_topic",
    "live_arm",
    "messages",
    "stamp_of",
    "stamp_seconds",
]
