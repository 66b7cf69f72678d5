"""The paper's claim on a dynamic arm (issue 14): LQR r = 0.001, K and K+FF (k = 10) on the
UR5 and the Panda (inertias from example-robot-data), a paper-style reference in each one's
workspace, through :class:`dqlqr.loop.plant.DynamicPlant`.

Run: ``python benchmarks/study_plant.py [--out docs] [--json study.json]``

- The reference is the paper's (:class:`dqlqr.trajectory.PaperTrajectory`), moved and rotated
  so that ``h_d(0)`` is the tool pose at ``Q_TARGET[robot]`` (:func:`placed_reference`); the
  arm starts 0.1 rad off in every joint, so each controller has an error to correct. Paper
  weights (``s = 0``, ``q`` knots, ``r = 0.001``), 3 s at 1 ms.
- The plant: the default dynamic plant (computed torque, 200 rad/s, 0.1 ms plant step, the
  URDF's torque limits), no noise.
- Table: Err., Vel. (the kinematic plant's beside them), peak ``|tau_i| / effort_i``, the
  fraction of periods saturated, the torque variation ``integral ||d tau / dt|| dt`` (over
  the run, and from ``t = 0.1 s`` on, past the start from rest) and the peak joint acceleration.
- ``plant_torques.png``: ``tau_i / effort_i`` over time, per robot and controller.
- ``plant_latency.png``: Err. against the latency, 0 to 10 control periods (left) and on to
  200 (right), where each controller stops tracking. All 3 x 20 runs of a robot are one batch
  of ``dqlqr.simulate_many`` (the plant takes one latency per run).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

import dqlqr
from common import machine, pin_blas
from dqlqr import dualquat as dq
from dqlqr.loop.plant import DynamicPlant
from dqlqr.trajectory import PaperTrajectory

#: Where each arm's reference starts (its tool pose there is ``h_d(0)``). The UR5's is the one
#: of 40 random placements around ``(0.3, -1.3, 1.8, -2.0, -1.0, 0.0)`` whose K run had the
#: lowest peak joint speed: the paper's orientation motion (a half-turn about a moving axis)
#: takes most UR5 placements close to a wrist singularity (10-17 rad/s joint speeds at
#: ``(0, -1.2, 1.6, -1.9, -1.57, 0.3)``, the tests' UR5 pose).
Q_TARGET = {
    "ur5": (-0.16, -1.19, 2.04, -1.26, -1.56, -0.03),
    "panda": (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
}
OFFSET = 0.1  # rad, in every joint, alternating sign: the start q0 = Q_TARGET + offsets
HORIZON, STEP = 3.0, 1e-3
WEIGHTS = {"s": 0.0, "q": [[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]], "r": 0.001}
LATENCIES = [*range(11), 15, 20, 30, 40, 50, 70, 100, 150, 200]
LABELS = {"lqr": "LQR r=0.001", "k": "K k=10", "kff": "K+FF k=10"}


def placed_reference(robot: dqlqr.Robot, q: Any) -> PaperTrajectory:
    """The paper's reference moved so that ``h_d(0) = h(q)``: ``r_o = r(q) r_paper(0)*`` and
    ``c = p(q) - (t_paper(0) - c_paper)``."""
    h = robot.pose(np.asarray(q, dtype=np.float64))
    paper = PaperTrajectory()
    h0, _ = paper.sample(0.0)
    r_o = dq.qmul(h[:4], dq.qconj(h0[:4]))
    center = dq.translation(h) - (dq.translation(h0) - paper.center)
    return PaperTrajectory(center=center, orientation_offset=r_o / np.linalg.norm(r_o))


def start(robot_name: str) -> np.ndarray:
    q = np.array(Q_TARGET[robot_name])
    return q + OFFSET * np.where(np.arange(q.size) % 2 == 0, 1.0, -1.0)


def controllers(schedule: dqlqr.Schedule) -> dict[str, dqlqr.Controller]:
    return {
        "lqr": dqlqr.LQRController(schedule),
        "k": dqlqr.ProportionalController(10.0),
        "kff": dqlqr.FeedforwardController(10.0),
    }


def run(robot_name: str) -> dict[str, Any]:
    """The kinematic runs, and one batch of every controller at every latency."""
    robot = dqlqr.load_robot(robot_name)
    traj = placed_reference(robot, Q_TARGET[robot_name])
    q0 = start(robot_name)
    schedule = dqlqr.plan(traj, dqlqr.Weights(**WEIGHTS), horizon=HORIZON, step=STEP)
    ctrls = controllers(schedule)
    kins = dqlqr.simulate_many(robot, q0, traj, list(ctrls.values()), HORIZON, STEP)
    n = len(LATENCIES)
    sweep = dqlqr.simulate_many(
        robot,
        q0,
        traj,
        [c for c in ctrls.values() for _ in LATENCIES],
        HORIZON,
        STEP,
        plant=DynamicPlant(latency=LATENCIES * len(ctrls)),
        errors="return",
    )
    rows, traces = [], {}
    for j, kind in enumerate(ctrls):
        kin = kins[j].meta["metrics"]
        runs = sweep[j * n : (j + 1) * n]
        traces[kind] = runs[LATENCIES.index(0)]
        m = traces[kind].meta["metrics"]
        keys = ("error", "velocity", "peak_torque_ratio", "saturated_fraction")
        keys += ("torque_variation", "torque", "peak_joint_acceleration")
        keys += ("speed_variation", "command_variation")
        rows.append(
            {
                "robot": robot_name,
                "controller": kind,
                "error_kinematic": kin["error"],
                "velocity_kinematic": kin["velocity"],
                **{k: m[k] for k in keys},
                "torque_variation_after_0_1s": float(
                    np.sum(traces[kind].records["tau_variation"][round(0.1 / STEP) : -1])
                ),
                "error_vs_latency": [
                    r.meta["metrics"]["error"] if isinstance(r, dqlqr.Trace) else None for r in runs
                ],
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    # where K's torque variation comes from: within the periods (the held command's staircase)
    k0 = round(0.1 / STEP)
    tau = traces["k"].records["tau"]
    slow = dqlqr.simulate(
        robot, q0, traj, ctrls["k"], HORIZON, STEP, plant=DynamicPlant(bandwidth=50.0)
    )
    rows[1]["torque_variation_sampled_after_0_1s"] = float(
        np.sum(np.linalg.norm(np.diff(tau[k0:-1], axis=0), axis=1))
    )
    rows[1]["torque_variation_after_0_1s_at_50_rad_s"] = float(
        np.sum(slow.records["tau_variation"][k0:-1])
    )
    return {"rows": rows, "traces": traces, "effort": np.asarray(robot.model.effortLimit)}


def torque_figure(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robots = list(results)
    fig, axes = plt.subplots(len(robots), 3, figsize=(12, 3.2 * len(robots)), sharex=True)
    for r, name in enumerate(robots):
        effort = results[name]["effort"]
        for c, (kind, tr) in enumerate(results[name]["traces"].items()):
            ax = axes[r, c]
            ratio = tr.records["tau"] / effort
            for j in range(ratio.shape[1]):
                ax.plot(tr.t, ratio[:, j], lw=0.8, label=f"joint {j + 1}")
            ax.set_ylim(-1.1, 1.1)
            ax.set_title(f"{name}: {LABELS[kind]}", fontsize=9)
            ax.grid(alpha=0.3)
            if c == 0:
                ax.set_ylabel("tau_i / effort_i")
            if r == len(robots) - 1:
                ax.set_xlabel("t (s)")
        axes[r, -1].legend(fontsize=6, loc="lower right", ncol=2)
    fig.suptitle("Joint torques on the dynamic plant (computed torque, 200 rad/s, URDF limits)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def latency_figure(results: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(11, 3.4 * len(results)), squeeze=False)
    for r, (name, res) in enumerate(results.items()):
        for c, last in enumerate((10, LATENCIES[-1])):
            ax = axes[r, c]
            for row in res["rows"]:
                pts = [
                    (lat, e)
                    for lat, e in zip(LATENCIES, row["error_vs_latency"], strict=True)
                    if lat <= last and e is not None
                ]
                ax.semilogy(*zip(*pts, strict=True), "o-", ms=3, label=LABELS[row["controller"]])
            ax.set_title(f"{name}: latency 0 to {last} control periods", fontsize=9)
            ax.set_xlabel("latency (control periods of 1 ms)")
            ax.set_ylabel("Err. = integral of ||e|| dt")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--robots", nargs="+", default=list(Q_TARGET))
    args = parser.parse_args()
    print(machine(), flush=True)
    with pin_blas():
        results = {name: run(name) for name in args.robots}
    torque_figure(results, args.out / "plant_torques.png")
    latency_figure(results, args.out / "plant_latency.png")
    rows = [row for res in results.values() for row in res["rows"]]
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows}, indent=1))
    print(
        "| robot | controller | Err. (kin.) | Err. | Vel. (kin.) | Vel. | peak tau/effort | "
        "saturated | torque variation (N m) | from 0.1 s | peak qddot (rad/s^2) | Acc. | "
        "command variation |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['robot']} | {LABELS[r['controller']]} | {r['error_kinematic']:.4f} | "
            f"{r['error']:.4f} | {r['velocity_kinematic']:.3f} | {r['velocity']:.3f} | "
            f"{r['peak_torque_ratio']:.2f} | {100 * r['saturated_fraction']:.1f}% | "
            f"{r['torque_variation']:.0f} | {r['torque_variation_after_0_1s']:.0f} | "
            f"{r['peak_joint_acceleration']:.0f} | {r['speed_variation']:.4f} | "
            f"{r['command_variation']:.2f} |"
        )
    for r in rows:
        if "torque_variation_sampled_after_0_1s" in r:
            print(
                f"{r['robot']} K: torque variation from 0.1 s "
                f"{r['torque_variation_after_0_1s']:.0f} "
                f"N m; sampled once a period {r['torque_variation_sampled_after_0_1s']:.0f}; at a "
                f"50 rad/s bandwidth {r['torque_variation_after_0_1s_at_50_rad_s']:.0f}"
            )
    print("Err. against latency (control periods; None: the run diverged):")
    for r in rows:
        pairs = ", ".join(
            f"{lat}: {'None' if e is None else f'{e:.4f}'}"
            for lat, e in zip(LATENCIES, r["error_vs_latency"], strict=True)
        )
        print(f"  {r['robot']} {LABELS[r['controller']]}: {pairs}")
    assert all(math.isfinite(r["error"]) for r in rows)


if __name__ == "__main__":
    main()
