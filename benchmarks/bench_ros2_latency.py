"""Issue 32: a command's round trip over DDS on loopback at 500 Hz, p50 and p99.

Run: ``python benchmarks/bench_ros2_latency.py [--rate 500] [--seconds 5] [--domain D]``
(``pip install -e ".[ros2]"``).

The ROS 2 arm (:class:`dqlqr.live.ros2.Ros2Arm`, on the COMAU's six joints) against the peer
of the tests (``tests/ros2_peer.py --echo``, its own process): the peer answers each
``std_msgs/Float64MultiArray`` command at once with a ``sensor_msgs/JointState`` whose
positions are the command's values. Once per period the benchmark sends a command with a new
value and spins on ``arm.read()`` until the state carrying that value comes back: the round
trip is ``command()`` + DDS both ways + the peer's Python + ``read()``, what a ros2_control
driver adds to a control cycle, less its own update. On loopback only (``CYCLONEDDS_URI``
names the ``lo`` interface), the domain random unless given. BLAS on one thread (nothing here
uses it; pinned as every benchmark is).

Printed: p50, p99 and max in microseconds, the lost round trips (none came back within 50 ms),
and the machine with its load average.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from common import machine, pin_blas
from dqlqr import load_robot
from dqlqr.live.ros2 import Ros2Arm, Ros2Settings

ROOT = Path(__file__).resolve().parents[1]
LOOPBACK = (
    '<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
    "</General></Domain></CycloneDDS>"
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=500.0)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--domain", type=int, default=random.SystemRandom().randrange(1, 233))
    args = p.parse_args()
    os.environ["CYCLONEDDS_URI"] = LOOPBACK
    robot = load_robot("comau_smart_six")
    joints = ",".join(robot.joint_names)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), *sys.path])}
    peer = subprocess.Popen(
        [sys.executable, str(ROOT / "tests" / "ros2_peer.py"), "--domain", str(args.domain),
         "--echo", "--state-joints", joints, "--command-joints", joints,
         "--q0", ",".join(["0"] * robot.nv), "--lifetime", str(args.seconds + 30)],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    assert peer.stdout is not None and peer.stdout.readline().strip() == "ready"
    try:
        with pin_blas():
            rtt, lost = measure(robot, args.domain, args.rate, args.seconds)
    finally:
        peer.terminate()
        peer.wait(10)
    us = np.array(rtt) * 1e6
    print(machine())
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(
        f"round trip of a command over DDS on loopback at {args.rate:g} Hz, {len(us)} commands:"
        f" p50 {np.percentile(us, 50):.0f} us, p99 {np.percentile(us, 99):.0f} us, max "
        f"{us.max():.0f} us; {lost} lost (none back within 50 ms)"
    )


def measure(robot: object, domain: int, rate: float, seconds: float) -> tuple[list[float], int]:
    arm = Ros2Arm(robot, Ros2Settings(domain=domain, stale=1.0), wait=False)
    value = np.zeros(6)
    # the peer answers commands only: send until the first answer (discovery), then time
    deadline = time.monotonic() + 10.0
    while True:
        arm.command(value)
        try:
            arm.wait(0.05)
            break
        except Exception:
            if time.monotonic() > deadline:
                raise
    period = 1.0 / rate
    rtt: list[float] = []
    lost = 0
    start = time.monotonic()
    for i in range(1, round(seconds * rate) + 1):
        slot = start + i * period
        while time.monotonic() < slot:
            time.sleep(min(5e-4, max(0.0, slot - time.monotonic() - 2e-4)))
        value[0] = float(i)
        t0 = time.perf_counter()
        arm.command(value)
        while True:
            q = arm.read()[1]
            now = time.perf_counter()
            if q[0] == i:
                rtt.append(now - t0)
                break
            if now - t0 > 0.05:
                lost += 1
                break
    print(f"{arm.subscribers()} subscriber(s) on the command topic")
    arm.stop()
    return rtt, lost


if __name__ == "__main__":
    main()
