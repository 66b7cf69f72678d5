"""Shared pieces of the side-by-side benchmarks: timing, the machine, and the DQ Robotics peer.

The peer is DQ Robotics (``pip install -e ".[bench]"`` installs it; it is never a run-time
dependency of dqlqr). Its COMAU Smart Six is the modified DH table of
``shared/notes/reading-the-paper.md`` with the tool ``Rx(pi) Rz(pi)`` as effector; every
benchmark checks that its ``fkm`` equals our pose before timing anything.

In the DQ Robotics 26.4 wheel ``1 - x`` returns ``x - 1`` for a DQ ``x``, so the peer code
writes ``DQ([1.0]) - x``.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
# the DQ Robotics peer (its COMAU, the paper's reference in DQ objects) lives in the test suite,
# which checks Table I against it (tests/dqrobotics_peer.py); the benchmarks time it
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from dqrobotics_peer import (
    POSE_THETA0,
    THETA0,
    check_peer_model,
    comau_dqrobotics,
    peer_reference,
)

__all__ = ["POSE_THETA0", "THETA0", "check_peer_model", "comau_dqrobotics", "peer_reference"]


def pin_blas() -> Any:
    """A context manager that pins every BLAS loaded so far to one thread (threadpoolctl)."""
    import scipy.linalg  # noqa: F401 -- load scipy's own OpenBLAS so that the pin covers it
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1)


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """The median over ``repeats`` of the wall time of ``fn()`` in seconds (after warm-up)."""
    return statistics.median(wall_times(fn, repeats, warmup))


def wall_times(fn: Callable[[], object], repeats: int, warmup: int = 1) -> list[float]:
    """The wall times (s) of ``repeats`` calls ``fn()``, after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def interleaved(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Wall times (s) of each ``fn()``, ``repeats`` rounds, the functions taking turns.

    Taking turns puts the same machine load on each side (other jobs come and go on a shared
    2-core machine), so the ratio of medians is steadier than either median.
    """
    for fn in fns.values():
        fn()  # warm up: lazy imports, caches
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return times


def med(xs: list[float]) -> float:
    """The median."""
    return statistics.median(xs)


def machine() -> str:
    """One line: cores, CPU model, Python, numpy, Pinocchio and DQ Robotics versions."""
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = [f"Python {platform.python_version()}", f"numpy {np.__version__}"]
    try:
        import pinocchio

        versions.append(f"pin {pinocchio.__version__}")
    except ImportError:
        pass
    try:
        from importlib.metadata import version

        versions.append(f"dqrobotics {version('dqrobotics')}")
    except Exception:
        pass
    return f"{os.cpu_count()} cores, {cpu}; " + ", ".join(versions)


def verdict(ratio: float, target: float, what: str) -> str:
    """``ratio = ours / peer``; PASS when it is at most ``target``."""
    ok = ratio <= target
    return f"{what}: ratio {ratio:.3f} (target <= {target:g}) {'PASS' if ok else 'FAIL'}"


# ------------------------------------------------------------------------ DQ Robotics


def checked_peer(robot: Any) -> Any:
    """The DQ Robotics COMAU Smart Six, checked against ``robot`` (ours) before any timing:
    :func:`comau_dqrobotics`, then :func:`check_peer_model`."""
    peer = comau_dqrobotics()
    check_peer_model(peer, robot)
    return peer


def peer_kff_loop(
    peer: Any,
    theta0: np.ndarray,
    h_d: np.ndarray,
    dh_d: np.ndarray,
    step: float,
    k: float = 10.0,
    record: bool = False,
) -> Any:
    """The K+FF closed loop as a DQ Robotics user writes it, ``len(h_d)`` steps, the reference
    arriving as samples, wrapped in DQ objects each step (:func:`_peer_kff`).

    With ``record`` it returns the errors and task commands (to check it computes what ours
    does), else the final joints.
    """
    from dqrobotics import DQ

    return _peer_kff(peer, theta0, lambda i: (DQ(h_d[i]), DQ(dh_d[i])), len(h_d), step, k, record)


def peer_kff_loop_dq_reference(
    peer: Any, theta0: np.ndarray, n_steps: int, step: float, k: float = 10.0
) -> np.ndarray:
    """:func:`peer_kff_loop` with the reference built from DQ objects each step (the issue's peer).

    Returns the final joints.
    """
    return _peer_kff(peer, theta0, lambda i: peer_reference(i * step), n_steps + 1, step, k)


def _peer_kff(
    peer: Any,
    theta0: np.ndarray,
    reference: Callable[[int], tuple[Any, Any]],
    n: int,
    step: float,
    k: float,
    record: bool = False,
) -> Any:
    """``n`` steps of ``qdot = pinv(N) (K e - vec(x* dh_d))`` with ``e = 1 - x* h_d``,
    ``N = H8-(h_d) C8 J``, ``(h_d, dh_d) = reference(i)`` as DQ objects at step ``i``."""
    from dqrobotics import C8, DQ, conj, haminus8, vec8

    theta = np.array(theta0, dtype=float)
    one = DQ([1.0])
    c8 = C8()
    es, us = [], []
    for i in range(n):
        hd, dhd = reference(i)
        x = peer.fkm(theta)
        J = peer.pose_jacobian(theta)
        e = vec8(one - conj(x) * hd)
        N = haminus8(hd) @ c8 @ J
        b = k * e - vec8(conj(x) * dhd)
        qdot = np.linalg.pinv(N) @ b
        if record:
            es.append(e)
            us.append(-b)
        theta = theta + step * qdot
    if record:
        return np.array(es), np.array(us)
    return theta


def row(label: str, value: float, unit: str, width: int = 60) -> str:
    """One aligned line of a benchmark's report: ``label ... value unit``."""
    return f"{label:{width}s}{value:10.3f} {unit}"
