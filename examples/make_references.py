"""Write the reference CSVs of the examples: ``python examples/make_references.py``.

Each is a smooth motion starting at the arm's tool pose at a comfortable configuration: the
tool runs a horizontal circle of radius ``radius`` while turning back and forth by ``swing``
radians about a fixed axis of the tool,

    ``p(t) = p0 + radius (cos(w t) - 1, sin(w t), 0)``,
    ``r(t) = r0 (cos(a/2) + sin(a/2) n)``,  ``a = swing sin(w t)``,  ``n = (1, 1, 1)/sqrt(3)``,

sampled every ``step`` seconds into ``t,x,y,z,qw,qx,qy,qz`` rows, each written with ``qw >= 0``
(as most tools write quaternions; dqlqr puts the samples on the side of the start pose).

- ``ur5/ref.csv``: the tutorial's UR5 example, 2001 rows at 1 ms (0.1 m circle, +-0.3 rad).
- ``kinova/ref.csv``: a Kinova Jaco (j2s6s200, from example-robot-data; three continuous
  joints), 201 rows at 10 ms (3 cm circle, +-0.15 rad), within its 0.63 rad/s joint speeds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import dqlqr
from dqlqr import dualquat as dq

HERE = Path(__file__).resolve().parent

#: (robot loader arguments, configuration at the start of the motion, horizon, step, radius,
#: swing, output file)
EXAMPLES = {
    "ur5": (
        {"name": "ur5"},
        [0.0, -1.2, 1.6, -1.9, -1.57, 0.3],
        2.0,
        0.001,
        0.1,
        0.3,
        HERE / "ur5" / "ref.csv",
    ),
    "kinova": (
        {"urdf": HERE / "kinova" / "kinova.urdf", "frame": "j2s6s200_end_effector"},
        [0.0, 2.9, 1.3, -2.07, 1.4, 0.0],
        2.0,
        0.01,
        0.03,
        0.15,
        HERE / "kinova" / "ref.csv",
    ),
}


def wobble_samples(
    h0: np.ndarray, horizon: float, step: float, radius: float, swing: float
) -> np.ndarray:
    """Rows ``t, x, y, z, qw, qx, qy, qz`` of the motion of the module docstring from ``h0``."""
    r0, p0 = h0[:4], dq.translation(h0)
    n = np.ones(3) / np.sqrt(3.0)
    t = np.arange(round(horizon / step) + 1) * step
    a = swing * np.sin(np.pi * t)
    turn = np.concatenate([np.cos(a / 2)[:, None], np.sin(a / 2)[:, None] * n], axis=1)
    r = dq.qmul(r0, turn)
    r = r * np.where(r[:, :1] < 0, -1.0, 1.0)
    p = np.stack(
        [
            p0[0] + radius * (np.cos(np.pi * t) - 1),
            p0[1] + radius * np.sin(np.pi * t),
            np.full_like(t, p0[2]),
        ],
        axis=1,
    )
    return np.column_stack([t, p, r])


def write(name: str) -> Path:
    """Write the reference of example ``name`` (a key of :data:`EXAMPLES`); returns its path."""
    load, angles, horizon, step, radius, swing, path = EXAMPLES[name]
    robot = dqlqr.load_robot(**load)
    h0 = robot.pose(robot.configuration(angles))
    rows = wobble_samples(h0, horizon, step, radius, swing)
    np.savetxt(path, rows, delimiter=",", header="t,x,y,z,qw,qx,qy,qz", comments="", fmt="%.17g")
    return path


if __name__ == "__main__":
    for example in sys.argv[1:] or list(EXAMPLES):
        print(f"wrote {write(example)}")
