"""Issue 30, the claim table: the DQ-LQR family against K and K+FF on three plants, two arms.

Run: ``python benchmarks/study_family.py [--robots ur5 panda] [--plants kinematic dynamic
mujoco] [--json study_family.json] [--markdown table.md]``

The setting is the dynamic-plant study's (``benchmarks/study_plant.py``): the paper's reference
placed at a pose of each arm (:func:`study_plant.placed_reference`), the arm 0.1 rad off in every
joint, 3 s at 1 ms; the plants are the kinematic arm, the default dynamic plant (computed torque,
200 rad/s, 0.1 ms plant step, the URDF's torque limits) and MuJoCo behind the same loop.

Controllers: K and K+FF (``k = 10``, K+FF's feed-forward from the current pose, the paper's) and
four members of the LQR family, each planned by lsoda: the paper's LQR, the feed-forward LQR, the
rate-penalised LQR and the rate-penalised feed-forward LQR.

**The weights, by a rule** (no row tuned by hand): ``s = 0``, ``r = 0.001`` and ``Q = alpha
q_paper(t)`` (the paper's knots scaled), with ``alpha`` chosen per arm, plant and member so that
its Err. equals K+FF's on that plant within 5% (a log-spaced bracket, then secant steps on
``log Err`` against ``log alpha``, at most :data:`ITERATIONS`); the rate weight of both rate
members is ``W = r (0.1 s)^2 I8 = 1e-5 I8``: the command's rate costs as much as its size over a
0.1 s time scale. A member that cannot reach K+FF's Err. (its closed loop refused or diverging at
the alpha it would need) is reported at its closest, with the numbers.

**The goals**, per arm and plant: a rate-penalised member at K+FF's Err. with at most 0.1x K+FF's
peak command rate, at most 0.5x its peak joint acceleration and at most its torque variation
(the dynamic plants; the kinematic arm has no torques, and its joint acceleration is that of the
commanded joint velocity, ``max |qdot_k - qdot_(k-1)| / tau``).

Columns: Err., Vel., Acc. (``speed_variation``), ``command_variation``, ``peak_command_rate``,
torque variation (``integral ||d tau / dt|| dt``), peak torque rate (``max_k ||tau_k -
tau_(k-1)|| / tau`` at the periods' starts), peak joint acceleration and the saturated periods.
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
from study_plant import HORIZON, Q_TARGET, STEP, placed_reference, start

R, RATE_W, K = 0.001, 1e-5, 10.0
Q_KNOTS = [[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]]
MEMBERS = {
    "lqr": (None, False),
    "lqr_ff": (None, True),
    "rate": (RATE_W, False),
    "rate_ff": (RATE_W, True),
}
LABELS = {
    "lqr": "LQR (paper's)",
    "lqr_ff": "feed-forward LQR",
    "rate": "rate-penalised LQR",
    "rate_ff": "rate-penalised feed-forward LQR",
    "k": "K k=10",
    "kff": "K+FF k=10",
}
BRACKET = [10.0**p for p in (-1, 0, 1, 2, 3, 4, 5)]
ITERATIONS = 4
MATCH = 0.05


def weights(member: str, alpha: float) -> dqlqr.Weights:
    rate, ff = MEMBERS[member]
    q = [[t, alpha * v] for t, v in Q_KNOTS]
    return dqlqr.Weights(s=0.0, q=q, r=R, rate=rate, feedforward=ff)


def make_plant(kind: str) -> Any:
    if kind == "kinematic":
        return None
    if kind == "dynamic":
        from dqlqr.loop.plant import DynamicPlant

        return DynamicPlant()
    from dqlqr.loop.mujoco import MujocoPlant

    return MujocoPlant()


def controller(traj: Any, member: str, alpha: float) -> Any:
    """The member's LQR controller at ``alpha``, or the reason it cannot be planned."""
    try:
        schedule = dqlqr.plan(traj, weights(member, alpha), HORIZON, STEP, solver="lsoda")
    except dqlqr.DqlqrError as exc:
        return str(exc)
    return dqlqr.LQRController(schedule)


def run_all(robot: Any, q0: Any, traj: Any, plant_kind: str, ctrls: list[Any]) -> list[Any]:
    """The runs of ``ctrls`` as one batch (an unplannable one: its reason)."""
    live = [i for i, c in enumerate(ctrls) if not isinstance(c, str)]
    traces = dqlqr.simulate_many(
        robot, q0, traj, [ctrls[i] for i in live], HORIZON, STEP,
        plant=make_plant(plant_kind), errors="return",
    )  # fmt: skip
    out: list[Any] = list(ctrls)
    for i, tr in zip(live, traces, strict=True):
        out[i] = tr if isinstance(tr, dqlqr.Trace) else str(tr)
    return out


def err(tr: Any) -> float:
    return tr.meta["metrics"]["error"] if isinstance(tr, dqlqr.Trace) else math.nan


def columns(tr: Any) -> dict[str, Any]:
    m = tr.meta["metrics"]
    out = {k: m[k] for k in ("error", "velocity", "speed_variation", "command_variation",
                             "peak_command_rate")}  # fmt: skip
    rec = tr.records or {}
    if "tau" in rec:
        tau = np.asarray(rec["tau"])[:-1]
        out["torque_variation"] = m["torque_variation"]
        out["peak_torque_rate"] = float(np.linalg.norm(np.diff(tau, axis=0), axis=1).max() / STEP)
        out["peak_joint_acceleration"] = m["peak_joint_acceleration"]
        out["saturated_periods"] = int(np.count_nonzero(np.asarray(rec["saturated"])[:-1]))
    else:  # the kinematic arm: the commanded joint velocity is followed exactly
        qd = np.asarray(tr.qdot)[:-1]
        acc = np.abs(np.diff(qd, axis=0, prepend=np.zeros((1, qd.shape[1])))) / STEP
        out.update(torque_variation=None, peak_torque_rate=None,
                   peak_joint_acceleration=float(acc.max()), saturated_periods=None)  # fmt: skip
    return out


def tune(robot: Any, q0: Any, traj: Any, plant_kind: str, target: float) -> dict[str, Any]:
    """Each member's alpha with Err. = ``target`` within :data:`MATCH` (module docstring),
    the members side by side: one batch per bracket point, then per secant step."""
    found: dict[str, tuple[float, Any]] = {}
    tried: dict[str, list[tuple[float, float, Any]]] = {m: [] for m in MEMBERS}
    batch = [(m, a) for m in MEMBERS for a in BRACKET]
    for it in range(ITERATIONS + 1):
        if not batch:
            break
        runs = run_all(robot, q0, traj, plant_kind, [controller(traj, m, a) for m, a in batch])
        for (m, a), tr in zip(batch, runs, strict=True):
            tried[m].append((a, err(tr), tr))
        batch = []
        for m in MEMBERS:
            if m in found:
                continue
            ok = [(a, e, tr) for a, e, tr in tried[m] if math.isfinite(e)]
            best = min(ok, key=lambda x: abs(math.log(x[1] / target)), default=None)
            if best is not None and abs(best[1] / target - 1) <= MATCH:
                found[m] = (best[0], best[2])
                continue
            if it == ITERATIONS or not ok:
                continue
            # secant on log Err against log alpha between the two points bracketing the target
            ok.sort()
            above = [x for x in ok if x[1] > target]
            below = [x for x in ok if x[1] < target]
            if not above or not below:
                continue  # the target is out of reach of the finite runs: reported as is
            (a0, e0, _), (a1, e1, _) = above[-1], below[0]
            if a1 <= a0:  # not monotone here: take the nearer pair in alpha
                a1, e1, _ = min(below, key=lambda x: abs(math.log(x[0] / a0)))
            slope = (math.log(e1) - math.log(e0)) / (math.log(a1) - math.log(a0))
            if slope == 0:
                continue
            a = math.exp(math.log(a0) + (math.log(target) - math.log(e0)) / slope)
            batch.append((m, a))
    out = {}
    for m in MEMBERS:
        if m in found:
            out[m] = {"alpha": found[m][0], "trace": found[m][1], "matched": True}
        else:
            ok = [(a, e, tr) for a, e, tr in tried[m] if math.isfinite(e)]
            best = min(ok, key=lambda x: abs(math.log(x[1] / target)), default=None)
            fails = sorted({str(tr)[:160] for _, e, tr in tried[m] if not math.isfinite(e)})
            out[m] = {
                "alpha": None if best is None else best[0],
                "trace": None if best is None else best[2],
                "matched": False,
                "closest_error": None if best is None else best[1],
                "refused": fails[:2],
            }
    return out


def study(robot_name: str, plant_kind: str) -> dict[str, Any]:
    robot = dqlqr.load_robot(robot_name)
    traj = placed_reference(robot, Q_TARGET[robot_name])
    q0 = start(robot_name)
    base = run_all(robot, q0, traj, plant_kind, [
        dqlqr.ProportionalController(K), dqlqr.FeedforwardController(K, feedforward="current"),
    ])  # fmt: skip
    rows = {"k": {"trace": base[0]}, "kff": {"trace": base[1]}}
    target = err(base[1])
    rows.update(tune(robot, q0, traj, plant_kind, target))
    table = []
    for name, r in rows.items():
        tr = r["trace"]
        row = {"robot": robot_name, "plant": plant_kind, "controller": name}
        row.update({k: v for k, v in r.items() if k != "trace"})
        if isinstance(tr, dqlqr.Trace):
            row.update(columns(tr))
        table.append(row)
        print(json.dumps(row), flush=True)
    return {"rows": table, "goals": goals(table)}


def goals(table: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's goals for each rate member, with the numbers (module docstring)."""
    kff = next(r for r in table if r["controller"] == "kff")
    out = {}
    for name in ("rate", "rate_ff"):
        r = next(x for x in table if x["controller"] == name)
        if "error" not in r:
            out[name] = {"met": False, "why": "no finite run"}
            continue
        checks = {
            "error within 5% of K+FF's": (r["error"] / kff["error"], 1 + MATCH, 1 - MATCH),
            "peak command rate <= 0.1x": (r["peak_command_rate"] / kff["peak_command_rate"], 0.1),
            "peak joint acceleration <= 0.5x": (
                r["peak_joint_acceleration"] / kff["peak_joint_acceleration"], 0.5),
        }  # fmt: skip
        if r.get("torque_variation") is not None:
            checks["torque variation <= 1x"] = (
                r["torque_variation"] / kff["torque_variation"],
                1.0,
            )
        res = {}
        for what, (ratio, hi, *lo) in checks.items():
            res[what] = {"ratio": ratio, "met": bool(ratio <= hi and (not lo or ratio >= lo[0]))}
        out[name] = {"met": all(v["met"] for v in res.values()), "checks": res}
    return out


def markdown(results: list[dict[str, Any]]) -> str:
    head = ("| robot | plant | controller | alpha | Err. | Vel. | Acc. | command var. | "
            "peak cmd rate (1/s) | torque var. (N m) | peak torque rate (N m/s) | "
            "peak qddot (rad/s^2) | saturated |")  # fmt: skip
    lines = [head, "|" + "---|" * 13]

    def f(x: Any, fmt: str) -> str:
        return "n/a" if x is None else format(x, fmt)

    for res in results:
        for r in res["rows"]:
            if "error" not in r:
                lines.append(f"| {r['robot']} | {r['plant']} | {LABELS[r['controller']]} | "
                             "no finite run |" + " |" * 9)  # fmt: skip
                continue
            alpha = r.get("alpha")
            mark = "" if r.get("matched", True) else " (not matched)"
            lines.append(
                f"| {r['robot']} | {r['plant']} | {LABELS[r['controller']]} | "
                f"{f(alpha, '.3g')}{mark} | {r['error']:.4f} | {r['velocity']:.3f} | "
                f"{r['speed_variation']:.4f} | {r['command_variation']:.2f} | "
                f"{r['peak_command_rate']:.1f} | {f(r['torque_variation'], '.0f')} | "
                f"{f(r['peak_torque_rate'], '.3g')} | {r['peak_joint_acceleration']:.1f} | "
                f"{f(r['saturated_periods'], 'd')} |"
            )
    lines.append("")
    lines.append("| robot | plant | member | goals met | Err./K+FF | cmd rate/K+FF | qddot/K+FF | "
                 "torque var./K+FF |")  # fmt: skip
    lines.append("|" + "---|" * 8)
    for res in results:
        r0 = res["rows"][0]
        for name, g in res["goals"].items():
            c = g.get("checks", {})

            def ratio(key: str, c: dict[str, Any] = c) -> str:
                v = next((v for k, v in c.items() if k.startswith(key)), None)
                return "n/a" if v is None else f"{v['ratio']:.3f} {'ok' if v['met'] else 'MISSED'}"

            lines.append(
                f"| {r0['robot']} | {r0['plant']} | {LABELS[name]} | "
                f"{'yes' if g['met'] else 'no'} | {ratio('error')} | {ratio('peak command')} | "
                f"{ratio('peak joint')} | {ratio('torque')} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=list(Q_TARGET))
    parser.add_argument("--plants", nargs="+", default=["kinematic", "dynamic", "mujoco"])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--markdown", type=Path, default=None)
    args = parser.parse_args()
    print(machine(), flush=True)
    with pin_blas():
        results = [study(r, p) for r in args.robots for p in args.plants]
    md = markdown(results)
    print(md)
    if args.markdown is not None:
        args.markdown.write_text(md + "\n")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
