"""The UR5 on a table: the tool driven into it (the reference dips 10 cm below the table top),
unconstrained and with the QP's obstacle rows, on the mujoco plant. Writes the figure of
docs/howto/mujoco.md and prints the two runs' contacts and torques.

Run: ``python examples/mujoco/table.py [--out docs/_static/mujoco_table.png]``
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.constraints import Plane
from dqlqr.loop.mujoco import MujocoPlant
from dqlqr.trajectory import FunctionTrajectory

HORIZON, STEP = 3.0, 1e-3
Q0 = np.array([0.1, -1.3, 1.7, -1.8, -1.57, 0.4])  # the tool pointing down, 0.25 m up
DEPTH = 0.35  # m: the reference goes this far down, 10 cm below the table top
#: The table top at z = 0 (the UR5's base stands on it); the tool, the flange and the wrist
#: (spheres on their frames' origins) keep 2 cm from it when the obstacle is avoided.
TABLE = Plane(
    name="table",
    point=[0.0, 0.0, 0.0],
    normal=[0.0, 0.0, 1.0],
    margin=0.02,
    frames=("tool0", "wrist_3_link", "wrist_2_link"),
    radii=(0.045, 0.06, 0.06),
)


def dip(robot: dqlqr.Robot) -> FunctionTrajectory:
    """The tool's start pose, moved down by ``DEPTH (1 - cos(pi t / 1.5)) / 2`` (down in 1.5 s,
    back up by 3 s), its orientation held."""
    h0 = robot.pose(Q0)
    r0, p0 = h0[:4], dq.translation(h0)
    w = np.pi / 1.5

    def parts(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=np.float64)
        z = np.zeros_like(t)
        dz = -DEPTH * (1 - np.cos(w * t)) / 2
        vz = -DEPTH * w * np.sin(w * t) / 2
        p = np.stack([z, p0[0] + z, p0[1] + z, p0[2] + dz], -1)
        v = np.stack([z, z, z, vz], -1)
        r = np.broadcast_to(r0, (*t.shape, 4))
        h = np.concatenate([r, 0.5 * dq.qmul(p, r)], -1)
        dh = np.concatenate([np.zeros_like(r), 0.5 * dq.qmul(v, r)], -1)
        return h, dh

    return FunctionTrajectory(lambda t: parts(t)[0], lambda t: parts(t)[1], name="dip")


def runs(horizon: float = HORIZON, plant_step: float = 1e-4) -> dict[str, Any]:
    """The unconstrained run (the table only in MuJoCo's world) and the constrained one (its
    rows in the QP too), both on the mujoco plant: their traces."""
    robot = dqlqr.load_robot("ur5")
    reference = dip(robot)
    schedule = dqlqr.plan(reference, dqlqr.Weights(s=0.0, q=1.0, r=0.001), horizon, STEP)
    out = {}
    for label, table in (("unconstrained", replace(TABLE, avoid=False)), ("QP", TABLE)):
        out[label] = dqlqr.simulate_many(
            robot,
            Q0,
            reference,
            [dqlqr.LQRController(schedule)],
            horizon,
            STEP,
            obstacles=[table],
            plant=MujocoPlant(step=plant_step, obstacles=[table]),
        )[0]
    return out


def figure(traces: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for label, tr in traces.items():
        t = tr.t
        z = dq.translation(tr.h)[:, 2]
        axes[0].plot(t, z * 100, label=f"{label}: tool0 height")
        axes[1].plot(t, tr.records["penetration"] * 1000, label=label)
        effort = np.asarray(tr.meta["plant"]["effort"])
        axes[2].plot(t, np.max(np.abs(tr.records["tau"]) / effort, axis=1), label=label)
    axes[0].plot(traces["QP"].t, dq.translation(traces["QP"].h_d)[:, 2] * 100, "k:",
                 label="reference")  # fmt: skip
    axes[0].axhline(0.0, color="saddlebrown", lw=2, label="table top")
    axes[0].set_ylabel("z (cm)")
    axes[1].set_ylabel("deepest contact (mm)")
    axes[2].set_ylabel("max |tau_i| / effort_i")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    c = {k: tr.meta["plant"]["contacts"] for k, tr in traces.items()}
    axes[0].set_title(
        "UR5 on MuJoCo, tool driven 10 cm into a table: periods in contact, unconstrained "
        f"{c['unconstrained']['count']}, QP {c['QP']['count']}",
        fontsize=9,
    )
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/_static/mujoco_table.png"))
    args = parser.parse_args()
    traces = runs()
    for label, tr in traces.items():
        m = tr.meta["metrics"]
        print(f"{label:14s} contacts {tr.meta['plant']['contacts']}, pairs "
              f"{tr.meta['plant']['contact_pairs']}; Err. {m['error']:.4f}, torque "
              f"{m['torque']:.1f} N m s, peak |tau|/effort {m['peak_torque_ratio']:.2f}, "
              f"saturated {m['saturated_fraction']:.3f}, min tool0 height "
              f"{dq.translation(tr.h)[:, 2].min() * 100:.1f} cm")  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    figure(traces, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
