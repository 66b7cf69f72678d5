"""Issue 11's speed target: a 256-point r sweep as a whole process against DQ Robotics loops.

Run: ``python benchmarks/bench_sweep.py [--repeats 3] [--peer-loops 3]``

Ours: the command ``dqlqr sweep paper --over time.step=0.001 --over weights.r=log:1e-4:1:256
--workers 1 -o <tmp>.csv`` as a whole process (interpreter start, imports, 256 DQ-LQR plans and
256 closed loops of 3000 steps, the results file), BLAS on one thread (environment variables
for the child). The peer: DQ Robotics K+FF loops of the same 3000 steps as a user writes them
(reference from DQ objects each step, ``numpy.linalg.pinv``), timed on ``--peer-loops`` loops
and scaled to 256. Target: ours / peer <= 1/20.

Then a breakdown of where the process's time goes, from the same sweep run once more inside
this process (``dqlqr.sweep``) with timers around its three parts: planning (``plan_many``), the
closed loops (``simulate_many``) and finishing each row (``Scenario.finish``: its cost ``J``
and checks); the rest of that run is the sweep's own work (grid, rows, file), and what the
whole command takes beyond that run is start-up (interpreter, imports, the CLI).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from common import (
    THETA0,
    checked_peer,
    machine,
    med,
    peer_kff_loop_dq_reference,
    pin_blas,
    row,
    verdict,
)

ROOT = Path(__file__).resolve().parents[1]
ONE_THREAD = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}


def sweep_command(out: Path, *over: str) -> list[str]:
    """``dqlqr sweep paper --over ... --workers 1 -q --overwrite -o out``."""
    overs = [part for o in over for part in ("--over", o)]
    return dqlqr_command(
        "sweep", "paper", *overs, "--workers", "1", "-q", "--overwrite", "-o", str(out)
    )


def dqlqr_command(*args: str) -> list[str]:
    """``dqlqr ARGS`` from this checkout, as a child process."""
    return [sys.executable, "-m", "dqlqr_cli.app", *args]


def child_env() -> dict[str, str]:
    """This checkout first on the path, BLAS on one thread."""
    path = os.pathsep.join([str(ROOT / "src"), str(ROOT / "cli"), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, **ONE_THREAD, "PYTHONPATH": path}


def time_command(cmd: list[str]) -> float:
    """Wall time of one whole command (it must succeed)."""
    start = time.perf_counter()
    subprocess.run(cmd, env=child_env(), check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


@contextlib.contextmanager
def timed(owner: Any, name: str, into: dict[str, float], label: str) -> Iterator[None]:
    """Add the wall time of every call of ``owner.name`` to ``into[label]`` inside the block."""
    original: Callable[..., Any] = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            into[label] = into.get(label, 0.0) + time.perf_counter() - start

    setattr(owner, name, wrapper)
    try:
        yield
    finally:
        setattr(owner, name, original)


def breakdown(points: int, out: Path) -> dict[str, float]:
    """Seconds of planning, loops, rows' finish and the rest, of one in-process sweep."""
    import dqlqr
    import dqlqr.loop
    import dqlqr.planner
    from dqlqr.scenario import Scenario

    parts: dict[str, float] = {}
    over = {"time.step": "0.001", "weights.r": f"log:1e-4:1:{points}"}
    with (
        pin_blas(),
        timed(dqlqr.planner, "plan_many", parts, "planning (plan_many)"),
        timed(dqlqr.loop, "simulate_many", parts, "closed loops (simulate_many)"),
        timed(Scenario, "finish", parts, "rows' cost J and checks (Scenario.finish)"),
    ):
        start = time.perf_counter()
        dqlqr.sweep("paper", over=over, out=out, overwrite=True)
        parts["total"] = time.perf_counter() - start
    assert len(parts) == 4, f"a timer saw no call: {sorted(parts)}"
    return parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--peer-loops", type=int, default=3)
    parser.add_argument("--points", type=int, default=256)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.csv"
        cmd = sweep_command(out, "time.step=0.001", f"weights.r=log:1e-4:1:{args.points}")
        tiny = sweep_command(Path(tmp) / "tiny.csv", "time.step=0.5", "weights.r=0.001")
        ours = [time_command(cmd) for _ in range(args.repeats)]
        startup = [time_command(tiny) for _ in range(args.repeats)]
        rows = out.read_text().splitlines()
        assert len(rows) == args.points + 1 and all(r.endswith(",ok") for r in rows[1:])
        parts = breakdown(args.points, Path(tmp) / "in-process.csv")
        assert (Path(tmp) / "in-process.csv").read_text().splitlines() == rows

    from dqlqr.robot import load_robot

    with pin_blas():
        peer = checked_peer(load_robot("comau_smart_six"))
        peer_times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            for _ in range(args.peer_loops):
                peer_kff_loop_dq_reference(peer, THETA0, 3000, 0.001)
            peer_times.append((time.perf_counter() - start) / args.peer_loops * args.points)

    print(machine())
    print(f"{args.points}-point r sweep, {args.repeats} rounds, BLAS 1 thread")
    print(row(f"dqlqr sweep ({args.points} plans + loops of 3000 steps), whole", med(ours), "s"))
    print(
        row(
            f"DQ Robotics: {args.points} K+FF loops (timed on {args.peer_loops}, scaled)",
            med(peer_times),
            "s",
        )
    )
    print(verdict(med(ours) / med(peer_times), 1 / 20, "issue 11, sweep vs DQ Robotics loops"))
    print("where the time goes (one in-process run of the same sweep):")
    total = parts.pop("total")
    print(row("  start-up: the command on a sweep of one 6-step run", med(startup), "s"))
    for label, seconds in parts.items():
        print(row(f"  {label}", seconds, "s"))
    own = total - sum(parts.values())
    print(row("  the sweep's own work (grid, rows, results file)", own, "s"))


if __name__ == "__main__":
    main()
