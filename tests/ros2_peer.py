"""A ros2_control-style arm of our own, for tests/test_ros2.py and benchmarks/ros2_latency.py.

Run as its own process (``python tests/ros2_peer.py --domain D ...``): over DDS it publishes
``sensor_msgs/JointState`` on ``rt/joint_states`` at ``--rate`` Hz, its joints in the order
``--state-joints`` (with an extra joint the controller does not drive), stamped with the wall
clock as ROS 2 stamps; and it holds the last ``std_msgs/Float64MultiArray`` it got on
``rt/forward_velocity_controller/commands`` (one velocity per ``--command-joints``, the forward
command controller's order), integrating it each period (``q += qdot dt``, the time that really
passed). Every command received is logged with its arrival time. ``--stop-after S`` stops the
joint states S s after the first command (a driver that died; commands are still logged).

It prints ``ready`` once it publishes; on SIGTERM (or after ``--lifetime`` s) it takes the
commands still queued and writes ``--log`` (.npz: ``t`` arrival times on the monotonic clock,
``commands`` (m, n) in the command order, ``q`` the final positions in ``--state-joints``
order). ``--echo`` instead answers each command at once with a joint state whose positions
are the command's values (benchmarks/bench_ros2_latency.py).

It uses the message types of :mod:`dqlqr.live.ros2` (checked against rosbags' in
tests/test_ros2.py), but none of the arm's code.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--rate", type=float, default=500.0)
    p.add_argument("--state-joints", required=True, help="comma-separated, the published order")
    p.add_argument("--command-joints", required=True, help="comma-separated, the command order")
    p.add_argument("--q0", required=True, help="comma-separated, in --state-joints order")
    p.add_argument("--stop-after", type=float, default=None)
    p.add_argument("--lifetime", type=float, default=30.0)
    p.add_argument("--log", default=None)
    p.add_argument("--echo", action="store_true")
    p.add_argument("--no-states", action="store_true", help="publish no joint state at all")
    args = p.parse_args(argv)

    from cyclonedds.core import Policy
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.qos import Qos
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    from dqlqr.live.ros2 import messages

    m = messages()
    state_joints = args.state_joints.split(",")
    command_joints = args.command_joints.split(",")
    q = np.array([float(x) for x in args.q0.split(",")])
    # command value j drives state joint to_state[j]
    to_state = np.array([state_joints.index(n) for n in command_joints])
    names = [*state_joints, "gripper_finger_joint"]  # one the controller does not drive

    dp = DomainParticipant(args.domain)
    # as ros2_control: joint_state_broadcaster and the forward command controller, reliable
    reliable = Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10)
    )
    writer = DataWriter(dp, Topic(dp, "rt/joint_states", m.JointState), qos=reliable)
    commands = Topic(dp, "rt/forward_velocity_controller/commands", m.Float64MultiArray)
    reader = DataReader(
        dp,
        commands,
        qos=Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepAll),
    )

    done = [False]
    signal.signal(signal.SIGTERM, lambda *_: done.__setitem__(0, True))
    log_t: list[float] = []
    log_cmd: list[list[float]] = []
    qdot = np.zeros(len(state_joints))
    header = m.Header(stamp=m.Time(sec=0, nanosec=0), frame_id="")

    def publish(velocity: list[float]) -> None:
        now = time.time()
        sec = int(now)
        header.stamp = m.Time(sec=sec, nanosec=int((now - sec) * 1e9))
        writer.write(
            m.JointState(
                header=header,
                name=names,
                position=[*q.tolist(), 0.02],
                velocity=velocity,
                effort=[],
            )
        )

    def take() -> None:
        for s in reader.take(N=1000):
            if hasattr(s, "data"):
                log_t.append(time.monotonic())
                log_cmd.append(list(s.data))

    period = 1.0 / args.rate
    start = last = time.monotonic()
    first_command: float | None = None
    if not args.no_states:
        publish([])
    print("ready", flush=True)
    next_tick = start + period
    while not done[0] and time.monotonic() - start < args.lifetime:
        if args.echo:
            got = reader.take(N=1000)
            for s in got:
                if hasattr(s, "data"):
                    q[to_state] = s.data
                    publish([])
            if not got:
                time.sleep(2e-5)
            continue
        now = time.monotonic()
        if now < next_tick:
            time.sleep(min(next_tick - now, 5e-4))
            continue
        next_tick += period
        q += qdot * (now - last)
        last = now
        n = len(log_cmd)
        take()
        if len(log_cmd) > n:
            cmd = np.array(log_cmd[-1])
            if cmd.size == len(command_joints):
                qdot = np.zeros(len(state_joints))
                qdot[to_state] = cmd
            if first_command is None:
                first_command = now
        stopped = (
            args.stop_after is not None
            and first_command is not None
            and now - first_command > args.stop_after
        )
        if not (stopped or args.no_states):
            publish([])
    take()
    if args.log:
        np.savez(
            args.log,
            t=np.array(log_t),
            commands=np.array(log_cmd).reshape(len(log_cmd), len(command_joints)),
            q=q,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
