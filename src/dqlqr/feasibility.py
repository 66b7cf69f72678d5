r"""Warnings about a reference the arm could not follow, read from a finished run.

A run completes whatever the reference asks; these say, with the time and the joint, where it
asked for what the arm cannot do, so a user does not take a poor error integral for a poor
controller:

- **near a singularity**: the smallest singular value of ``N`` (the trace's ``sigma_min``,
  the 6th for arms with more joints) fell below the pseudo-inverse's damping threshold, where
  ``N^+`` is damped least squares and the tool no longer moves along the lost direction;
- **joint speeds far beyond the limits**: some ``|qdot_i|`` exceeded :data:`SPEED_FACTOR`
  times the URDF's velocity limit of joint ``i``. (The paper's K run peaks at 2.6 times the
  COMAU's rated speeds in its first milliseconds, a controller's transient, not a reference
  out of reach; the factor leaves that alone.)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dqlqr.loop import Trace
from dqlqr.robot import Robot

#: A joint speed this many times its URDF limit is "far beyond" it.
SPEED_FACTOR = 3.0
#: The singularity threshold when the run's pseudo-inverse has none (``threshold = 0``).
DEFAULT_SIGMA = 1e-2


def reference_warnings(
    trace: Trace, robot: Robot, *, sigma_threshold: float = DEFAULT_SIGMA
) -> list[dict[str, Any]]:
    """The warnings of one finished run, each ``{"kind", "t", "joint", "value", "limit",
    "message"}`` (``kind`` ``"singular"`` or ``"speed"``), at most one of each kind: at the
    worst step."""
    out: list[dict[str, Any]] = []
    threshold = sigma_threshold if sigma_threshold > 0 else DEFAULT_SIGMA
    names = robot.coordinate_names()[1]
    sigma = np.asarray(trace.sigma_min, dtype=np.float64)
    speed = np.abs(np.asarray(trace.qdot, dtype=np.float64))
    if sigma.size and float(sigma.min()) < threshold:
        k = int(np.argmin(sigma))
        j = int(np.argmax(speed[k]))
        out.append(
            {
                "kind": "singular",
                "t": float(trace.t[k]),
                "joint": names[j],
                "value": float(sigma[k]),
                "limit": threshold,
                "message": (
                    f"t = {trace.t[k]:.3f} s: the reference takes the arm to a singularity "
                    f"(smallest singular value of N {sigma[k]:.2g}, below {threshold:g}; joint "
                    f"{names[j]} moving fastest, {speed[k, j]:.3g} rad/s): the tool cannot "
                    "follow it there"
                ),
            }
        )
    limits = robot.velocity_limits
    finite = np.isfinite(limits) & (limits > 0)
    if finite.any():
        ratio = np.where(finite, speed / np.where(finite, limits, 1.0), 0.0)
        k, j = (int(i) for i in np.unravel_index(int(np.argmax(ratio)), ratio.shape))
        if ratio[k, j] > SPEED_FACTOR and math.isfinite(ratio[k, j]):
            out.append(
                {
                    "kind": "speed",
                    "t": float(trace.t[k]),
                    "joint": names[j],
                    "value": float(speed[k, j]),
                    "limit": float(limits[j]),
                    "message": (
                        f"t = {trace.t[k]:.3f} s: joint {names[j]} runs at {speed[k, j]:.3g} "
                        f"rad/s, {ratio[k, j]:.1f} times its velocity limit {limits[j]:.3g} "
                        "rad/s: the arm cannot follow this reference at that speed"
                    ),
                }
            )
    return out
