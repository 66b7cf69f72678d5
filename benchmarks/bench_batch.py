"""Issue 10, point 5, targets 1 and 2: the batched closed loop against DQ Robotics and itself.

Run: ``python benchmarks/bench_batch.py [--repeats 5] [--sizes 1,16,64,256] [--before REV]``

1. **Per run-step cost of a batch.** ``simulate_many`` of ``m`` LQR runs of the paper's scenario
   on the 1 ms grid (3 s, 3001 steps each), ``r`` log-spaced over ``[1e-4, 1]`` (planned once,
   not timed), divided by ``m * 3001``; against one DQ Robotics K+FF control step (the paper's
   loop as a DQ Robotics user writes it, the reference built from DQ objects each step), timed
   in the same run, the two taking turns. Target at ``m = 256``: ratio <= 1/30.
2. **A batch of one against the loop before it** (``--before``, default the last commit before
   the batched loop, 69e6eab): one LQR run of the paper's scenario by ``dqlqr.simulate`` of each
   tree (``git archive`` of ``REV`` into a temporary folder, its package renamed
   ``dqlqr_before``), both in one process, taking turns; the median of the ratios. Target:
   ratio <= 1.10.

BLAS is pinned to one thread throughout.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from common import (
    THETA0,
    checked_peer,
    interleaved,
    machine,
    med,
    peer_kff_loop_dq_reference,
    pin_blas,
    row,
    verdict,
)

HERE = Path(__file__).resolve()
ROOT = HERE.parents[1]
HORIZON, STEP = 3.0, 0.001

CHILD = """
import json, sys, time
import numpy as np
from threadpoolctl import threadpool_limits
import scipy.linalg
THETA0 = np.array([0.0, 0.0, -np.pi / 2, 0.0, np.pi / 2, 0.0])


def run_of(package):
    dqlqr = __import__(package)
    trajectory = __import__(package + ".trajectory", fromlist=["PaperTrajectory"])
    weights = __import__(package + ".weights", fromlist=["Weights"])
    robot = dqlqr.load_robot("comau_smart_six")
    traj = trajectory.PaperTrajectory()
    c = dqlqr.LQRController(dqlqr.plan(traj, weights.Weights.paper(r=0.001), 3.0, 0.001))
    return lambda: dqlqr.simulate(robot, THETA0, traj, c, 3.0, 0.001)


with threadpool_limits(1):
    runs = {"before": run_of("dqlqr_before"), "now": run_of("dqlqr")}
    errors = {name: run().meta["metrics"]["error"] for name, run in runs.items()}  # warm-up
    times = {name: [] for name in runs}
    for _ in range(int(sys.argv[1])):
        for name, run in runs.items():
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
print(json.dumps({"seconds": times, "error": errors}))
"""


def renamed_tree(rev: str, folder: Path, package: str) -> Path:
    """``src/dqlqr`` and ``urdf/`` of ``rev`` (``git archive``) in ``folder``, the package renamed
    ``package`` (its imports rewritten), so that it imports beside this tree's ``dqlqr``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "src/dqlqr", "urdf"],
        check=True,
        capture_output=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    target = folder / "src" / package
    (folder / "src" / "dqlqr").rename(target)
    pattern = re.compile(r"\b(from|import) dqlqr\b|\"dqlqr\.")

    def rename(m: re.Match[str]) -> str:
        return f'"{package}.' if m.group(0).startswith('"') else f"{m.group(1)} {package}"

    for path in target.rglob("*.py"):
        path.write_text(pattern.sub(rename, path.read_text()))
    return folder / "src"


def batch_runs(m: int) -> tuple[object, list[object]]:
    """``m`` LQR controllers, ``r`` log-spaced over ``[1e-4, 1]``, planned by ``plan_many``."""
    import dqlqr
    from dqlqr.trajectory import PaperTrajectory
    from dqlqr.weights import Weights

    traj = PaperTrajectory()
    weights = [Weights.paper(r=float(r)) for r in np.logspace(-4, 0, m)]
    schedules = dqlqr.plan_many(traj, weights, HORIZON, STEP)
    return traj, [dqlqr.LQRController(s) for s in schedules]


def per_run_step(sizes: list[int], repeats: int) -> None:
    import dqlqr

    robot = dqlqr.load_robot("comau_smart_six")
    peer = checked_peer(robot)
    n1 = round(HORIZON / STEP) + 1
    peer_steps = 300  # the peer's step cost from a 0.3 s loop (the cost per step is flat)
    fns = {"peer": lambda: peer_kff_loop_dq_reference(peer, THETA0, peer_steps - 1, STEP)}
    for m in sizes:
        traj, controllers = batch_runs(m)
        fns[f"m={m}"] = lambda traj=traj, cs=controllers: dqlqr.simulate_many(
            robot, THETA0, traj, cs, HORIZON, STEP
        )
    times = interleaved(fns, repeats)
    peer_us = med(times["peer"]) / peer_steps * 1e6
    print(row("DQ Robotics K+FF control step", peer_us, "us"))
    for m in sizes:
        us = med(times[f"m={m}"]) / (m * n1) * 1e6
        print(row(f"dqlqr batch of {m:4d} LQR runs, per run-step", us, "us"), end="")
        print(f"   (1/{peer_us / us:.1f} of the peer step)")
    m = max(sizes)
    ratios = [
        a / (m * n1) / (b / peer_steps) for a, b in zip(times[f"m={m}"], times["peer"], strict=True)
    ]
    print(verdict(med(ratios), 1 / 30, f"target 1, batch of {m}: run-step vs DQ Robotics step"))


def batch_of_one(before: str, repeats: int) -> None:
    """One LQR run by ``dqlqr.simulate`` of this tree and of ``before``, in one process, taking
    turns ``3 * repeats`` times (the machine's speed drifts between processes)."""
    with tempfile.TemporaryDirectory() as tmp:
        old = renamed_tree(before, Path(tmp), "dqlqr_before")
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(3 * repeats)],
            env={"PYTHONPATH": f"{ROOT / 'src'}:{old}", "PATH": "/usr/bin:/bin"},
            check=True,
            capture_output=True,
            text=True,
        )
    res = json.loads(out.stdout)
    times, errors = res["seconds"], res["error"]
    print(
        row(
            f"dqlqr.simulate, one LQR run, 3001 steps, before ({before})",
            med(times["before"]) * 1e3,
            "ms",
        )
    )
    print(
        row(
            "dqlqr.simulate, one LQR run, 3001 steps, now (batch of one)",
            med(times["now"]) * 1e3,
            "ms",
        )
    )
    print(f"Err. before {errors['before']:.15g}, now {errors['now']:.15g}")
    ratio = med([a / b for a, b in zip(times["now"], times["before"], strict=True)])
    print(verdict(ratio, 1.10, "target 2, batch of one vs before"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", default="1,16,64,256")
    parser.add_argument("--before", default="69e6eab")
    args = parser.parse_args()
    print(machine())
    with pin_blas():
        per_run_step([int(s) for s in args.sizes.split(",")], args.repeats)
    batch_of_one(args.before, args.repeats)


if __name__ == "__main__":
    main()
