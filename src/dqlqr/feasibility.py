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
- **an avoided obstacle crossed** (:func:`constraint_warnings`): its distance went inside its
  margin, for example where the rows could not all hold (an acceleration bound too tight to
  stop in time);
- **a start in contact** (:func:`contact_warnings`): on the mujoco plant, the arm's collision
  geometry touches an obstacle or itself at ``q0``.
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


#: An avoided obstacle's distance this far (m) inside its margin is "crossed": well above the
#: rounding and the O(tau^2) slack of a feasible step (the constraints how-to's runs keep the
#: margin to the micrometre), well below what a relaxed row lets through (centimetres).
CROSSING_TOLERANCE = 1e-4


def run_warnings(
    trace: Trace, robot: Robot, *, sigma_threshold: float = DEFAULT_SIGMA
) -> list[dict[str, Any]]:
    """Every warning of one finished run: :func:`reference_warnings`, then
    :func:`constraint_warnings` and :func:`contact_warnings`."""
    return [
        *reference_warnings(trace, robot, sigma_threshold=sigma_threshold),
        *constraint_warnings(trace),
        *contact_warnings(trace),
    ]


def constraint_warnings(trace: Trace) -> list[dict[str, Any]]:
    """One ``{"kind": "obstacle", "obstacle", "frame", "t", "distance", "margin", "depth",
    "infeasible_steps", "message"}`` per avoided obstacle whose distance went more than
    :data:`CROSSING_TOLERANCE` inside its margin (at the closest step; ``depth`` the metres
    inside the margin), with the run's infeasible steps (``infeasible_steps``: rows relaxed,
    flag bit 32, as ``meta["constraints"]`` counts them): the QP could not keep it."""
    report = trace.meta.get("constraints")
    d_all = trace.records.get("distances") if trace.records else None
    if not report or d_all is None or not report.get("pairs"):
        return []
    pairs, out = report["pairs"], []
    infeasible = int(report.get("infeasible_steps", 0))
    for obs in report["obstacles"]:
        if not obs.get("avoid", True):
            continue
        cols = [n for n, pair in enumerate(pairs) if pair["obstacle"] == obs["name"]]
        d = np.asarray(d_all, dtype=np.float64)[:, cols]
        k, c = (int(i) for i in np.unravel_index(int(np.argmin(d)), d.shape))
        distance, margin = float(d[k, c]), float(obs["margin"])
        depth = margin - distance
        if not depth > CROSSING_TOLERANCE:
            continue
        frame = pairs[cols[c]]["frame"]
        through = f", {-distance * 1e3:.3g} mm through its surface" if distance < 0 else ""
        why = (
            f"; the rows could not all hold on {infeasible} step{'s' if infeasible != 1 else ''} "
            "(infeasible_steps: the obstacle's rows gave way)"
            if infeasible
            else ""
        )
        out.append(
            {
                "kind": "obstacle",
                "obstacle": obs["name"],
                "frame": frame,
                "t": float(trace.t[k]),
                "distance": distance,
                "margin": margin,
                "depth": depth,
                "infeasible_steps": infeasible,
                "message": (
                    f"t = {trace.t[k]:.3f} s: the arm (frame {frame!r}) came within "
                    f"{distance:.4g} m of obstacle {obs['name']!r}, {depth * 1e3:.3g} mm inside "
                    f"its margin {margin:g} m{through}{why}"
                ),
            }
        )
    return out


def contact_warnings(trace: Trace) -> list[dict[str, Any]]:
    """``{"kind": "start_contact", "pairs", "depth", "message"}`` when a run on the mujoco
    plant starts in contact (its plant's ``start_contacts``: each touching pair, obstacle or
    link first, with its depth in m): the contacts the run reports were there before it
    moved."""
    start = (trace.meta.get("plant") or {}).get("start_contacts")
    if not start:
        return []
    depth = max(c["depth"] for c in start)
    shown = ", ".join(f"{c['pair']} ({c['depth'] * 1e3:.3g} mm deep)" for c in start)
    return [
        {
            "kind": "start_contact",
            "pairs": [c["pair"] for c in start],
            "depth": depth,
            "message": (
                f"t = 0: the arm starts in contact in MuJoCo: {shown}; its collision "
                "geometry already touches there, before any command (start elsewhere, or move "
                "the obstacle)"
            ),
        }
    ]


#: A sampled reference whose times run this many horizons (or whose positions lie this many
#: reaches from the base) is out of scale: a unit was probably wrong.
SCALE_FACTOR = 20.0
#: Units a file may have used instead of seconds and metres, by their factor to them.
UNITS = {"milli": 1e-3, "centi": 1e-2}


def tool_reach(robot: Robot) -> float:
    """An upper bound on the tool's distance from the world origin (m): the lengths of the
    joint placements from the base to the tool frame, and the frame's own offset."""
    model = robot.model
    frame = model.frames[robot.frame_id]
    joint = int(frame.parentJoint)
    reach = float(np.linalg.norm(frame.placement.translation))
    while joint > 0:
        reach += float(np.linalg.norm(model.jointPlacements[joint].translation))
        joint = int(model.parents[joint])
    return reach


def scenario_warnings(scn: Any) -> list[dict[str, Any]]:
    """Warnings about a scenario's sampled reference before any run, each ``{"kind",
    "message", ...}``:

    - ``"renormalised"``: quaternions further than 1e-6 from unit norm (within 1e-3, as rounded
      files have them) were normalised; once, with how many rows and the worst;
    - ``"time_unit"``: the times run to more than :data:`SCALE_FACTOR` horizons, samples at
      least 0.5 s apart: probably milliseconds (dqlqr reads seconds);
    - ``"position_unit"``: positions lie more than :data:`SCALE_FACTOR` times the arm's reach
      (:func:`tool_reach`) from its base: probably millimetres or centimetres (dqlqr reads
      metres).
    """
    from dqlqr.trajectory import NORM_TOLERANCE, SampledTrajectory

    traj = scn.trajectory
    if not isinstance(traj, SampledTrajectory):
        return []
    out: list[dict[str, Any]] = []
    if traj.renormalised is not None:
        rows, worst, norm = traj.renormalised
        out.append(
            {
                "kind": "renormalised",
                "rows": rows,
                "message": (
                    f"{traj.source}: {rows} quaternion{'s' if rows != 1 else ''} off unit norm by "
                    f"more than {NORM_TOLERANCE:g} normalised (worst: row {worst + 1}, norm "
                    f"{norm:.9g}), as values rounded to a few decimals have them"
                ),
            }
        )
    t = traj.times
    spacing = float(np.median(np.diff(t)))
    if t[-1] > SCALE_FACTOR * scn.horizon and spacing >= 0.5:
        out.append(
            {
                "kind": "time_unit",
                "value": float(t[-1]),
                "message": (
                    f"{traj.source}: the times run to {t[-1]:g} s, samples {spacing:g} s apart, "
                    f"against a horizon of {scn.horizon:g} s: if they are in milliseconds, "
                    "divide them by 1000 (dqlqr reads seconds)"
                ),
            }
        )
    reach = tool_reach(scn.robot)
    far = float(np.linalg.norm(traj.positions, axis=1).max())
    if reach > 0 and far > SCALE_FACTOR * reach:
        # the unit that brings the farthest sample nearest the reach
        unit = min(UNITS, key=lambda u: abs(math.log(far * UNITS[u] / reach)))
        out.append(
            {
                "kind": "position_unit",
                "value": far,
                "limit": reach,
                "message": (
                    f"{traj.source}: positions lie up to {far:.4g} m from the base, "
                    f"{far / reach:.0f} times the reach of {scn.robot.name!r} ({reach:.3g} m): if "
                    f"they are in {unit}metres, divide them by {1 / UNITS[unit]:g} (dqlqr reads "
                    "metres)"
                ),
            }
        )
    return out
