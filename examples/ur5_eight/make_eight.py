"""Write ``eight.csv``, the UR5 figure-eight of ``eight.toml``.

Run: ``python examples/ur5_eight/make_eight.py``.

The tool runs a horizontal figure-eight (a lemniscate of Gerono) of half-width ``a`` in ``T``
seconds from its pose at a comfortable configuration, its orientation fixed:

    ``p(t) = p0 + a (sin(w t), sin(w t) cos(w t), 0)``,  ``w = 2 pi / T``,

sampled every 10 ms into ``t,x,y,z,qw,qx,qy,qz`` rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import dqlqr
from dqlqr import dualquat as dq

HERE = Path(__file__).resolve().parent
Q_START = [0.0, -1.2, 1.6, -1.9, -1.57, 0.3]
HALF_WIDTH, PERIOD, HORIZON, STEP = 0.1, 4.0, 4.0, 0.01


def main() -> None:
    robot = dqlqr.load_robot("ur5")
    h0 = robot.pose(np.array(Q_START))
    p0, r0 = dq.translation(h0), h0[:4]
    t = np.arange(round(HORIZON / STEP) + 1) * STEP
    w = 2 * np.pi / PERIOD
    p = p0 + HALF_WIDTH * np.stack([np.sin(w * t), np.sin(w * t) * np.cos(w * t), 0 * t], axis=1)
    q = np.tile(r0 if r0[0] >= 0 else -r0, (t.size, 1))
    rows = np.column_stack([t, p, q])
    np.savetxt(
        HERE / "eight.csv", rows, delimiter=",", header="t,x,y,z,qw,qx,qy,qz", comments="",
        fmt="%.12g",
    )  # fmt: skip


if __name__ == "__main__":
    main()
