"""The how-to's figure and table (docs/howto/collisions.md): unconstrained against constrained
runs on the kinematic, dynamic and MuJoCo plants, the closest distance recomputed by coal.

Run: ``python examples/collisions/figure.py [docs/_static/collisions.png]``

Three problems, each with references that run into trouble unconstrained:
the Panda folding its hand into its base, the UR5 closing its elbow onto its wrist
(self-collision, tests/collision_reference.py), and the UR5 sweeping its wrist through a box.
K+FF (k = 20) at 5 ms steps, the URDF's joint limits enforced, margin 1 cm, eta = 10 1/s.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

import dqlqr  # noqa: E402
from collision_reference import folding_reference  # noqa: E402
from dqlqr.constraints.collision import ArmGeometry  # noqa: E402
from dqlqr.constraints.obstacles import Box, SelfCollision  # noqa: E402
from dqlqr.constraints.rows import ObstacleRows  # noqa: E402
from dqlqr.limits import JointLimits  # noqa: E402
from dqlqr.loop.mujoco import MujocoPlant  # noqa: E402
from dqlqr.loop.plant import DynamicPlant  # noqa: E402

MARGIN, STEP = 0.01, 0.005


def problems() -> list[tuple[str, object, object, tuple]]:
    out = []
    for name in ("panda", "ur5"):
        robot = dqlqr.load_robot(name)
        arm = ArmGeometry(robot)
        sc = SelfCollision(name="self-collision", margin=MARGIN, arm_model=arm)
        out.append((f"{name}, self-collision", robot, folding_reference(robot), (sc,)))
    robot = dqlqr.load_robot("ur5")
    q = np.asarray(robot.home) + np.array([0.6, 0, 0, 0, 0, 0])
    centre = dqlqr.dualquat.translation(robot.pose(q)) + np.array([0.0, 0.0, 0.1])
    box = Box(
        name="box",
        center=centre,
        size=[0.1, 0.1, 0.1],
        orientation=[0.0, 0.0, 0.3],
        margin=MARGIN,
        arm="collision",
        arm_model=ArmGeometry(robot),
    )
    sweep = folding_reference(robot, fold=(1.0, 0, 0, 0, 0, 0))
    out.append(("ur5, box", robot, sweep, (box,)))
    return out


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "_static" / "collisions.png"
    probs = problems()
    fig, axes = plt.subplots(1, len(probs), figsize=(4.2 * len(probs), 3.4), sharey=True)
    print(
        "| problem | plant | run | Err. | Vel. | min distance (mm) | MuJoCo contacts | depth (mm) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for ax, (label, robot, ref, obstacles) in zip(axes, probs, strict=True):
        judge = ObstacleRows(robot, obstacles)
        for plant_name, color in (("kinematic", "C0"), ("dynamic", "C1"), ("mujoco", "C2")):
            for constrained in (False, True):
                plant = {
                    "kinematic": None,
                    "dynamic": DynamicPlant(step=0.0005),
                    "mujoco": MujocoPlant(step=0.0005, obstacles=obstacles),
                }[plant_name]
                trace = dqlqr.simulate(
                    robot,
                    robot.home,
                    ref,
                    dqlqr.FeedforwardController(20.0),
                    horizon=ref.duration,
                    step=STEP,
                    obstacles=obstacles if constrained else (),
                    plant=plant,
                    limits=JointLimits.from_robot(robot),
                )
                d = np.array([min(judge.distances(q, exact=True)) for q in trace.q])
                m = trace.meta["metrics"]
                contacts = trace.meta.get("plant", {}).get("contacts") or {}
                run = "constrained" if constrained else "unconstrained"
                mj = (
                    f"{contacts['count']} | {1e3 * contacts['max_penetration']:.1f}"
                    if contacts
                    else "- | -"
                )
                print(
                    f"| {label} | {plant_name} | {run} | {m['error']:.4f} | "
                    f"{m['velocity']:.3f} | {1e3 * d.min():.1f} | {mj} |"
                )
                ax.plot(
                    trace.t,
                    1e3 * d,
                    color=color,
                    ls="-" if constrained else ":",
                    label=f"{plant_name}{'' if constrained else ' (free)'}",
                )
        ax.axhline(1e3 * MARGIN, color="k", lw=0.8, ls="--")
        ax.set_title(label)
        ax.set_xlabel("t (s)")
        ax.set_ylim(-100, 120)
    axes[0].set_ylabel("closest distance, coal (mm)")
    axes[-1].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
