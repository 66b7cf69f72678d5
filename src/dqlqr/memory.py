"""How much memory a run needs, how much the machine has, and refusing a run that cannot fit.

A run keeps every step (the trace, and for LQR the packed schedule), so its memory grows
linearly with ``N = horizon / step``. Per step, in float64 words:

- the trace: ``t``, ``q`` (nq), ``qdot`` (nv), ``h``, ``h_d``, ``e``, ``u``, ``u_arm`` (8
  each), ``sigma_min``: ``42 + nq + nv`` words, and one byte of limit flags;
- the reference sampled on the grid, ``h_d`` and ``dh_d``: 16 words;
- LQR's schedule: ``t``, the upper triangle of ``P`` (36) and ``xi`` (8): 45 words.

With :data:`OVERHEAD` for the temporaries and the allocator's slack beside them,
:data:`LOOP_BYTES` for the closed loop's own per-step bytes and :data:`BASELINE` for the
interpreter and Pinocchio, this covers the peak resident memory measured on the paper's arm
(``python benchmarks/bench_memory_estimate.py``: 5 to 120 s horizons, LQR and K, the estimate
1.15 to 1.35 times the peak; ``tests/test_first_hour.py`` checks a 60 s run of each).

The memory available is the smallest of: the kernel's ``MemAvailable`` (``/proc/meminfo``),
the address-space limit (``ulimit -v``) less what the process already maps, and the cgroup's
``memory.max`` less its ``memory.current`` (a container's limit).
"""

from __future__ import annotations

import resource
from pathlib import Path

from dqlqr.errors import RunError

#: Bytes of the interpreter, numpy, scipy and Pinocchio before a run starts.
BASELINE = 160 * 2**20
#: A factor on the per-step arrays for the temporaries made beside them, and the closed loop's
#: own bytes per step beyond them, both calibrated on the measured peaks
#: (``benchmarks/bench_memory_estimate.py``: on the batched loop, whose per-step matrices are
#: built a chunk at a time, the peak grows by about 1.0 kB a step with LQR and 0.6 kB with K
#: on the 6-joint COMAU; re-measure when the loop changes).
OVERHEAD = 1.4
#: The closed loop's own bytes per step beyond the per-step arrays (see :data:`OVERHEAD`).
LOOP_BYTES = 0
#: Pinocchio's models of :meth:`dqlqr.robot.Robot.pose_and_jacobian_many` (forests of at most 80
#: degrees of freedom, whose ``Data`` hold ``n^3``-sized tensors: about 32 MB in all, measured),
#: made by a batch of runs, and by the cost ``J`` of a trace without ``u_arm`` (the kinematics of
#: its whole trace).
FORESTS = 36 * 2**20


def run_bytes(n_steps: int, nq: int, nv: int, *, lqr: bool) -> int:
    """An estimate of the peak memory (bytes) of a run of ``n_steps`` steps (see the module)."""
    words = 42 + nq + nv + 16 + (45 if lqr else 0)
    per_step = OVERHEAD * (8 * words + 1) + LOOP_BYTES
    return int(BASELINE + FORESTS + per_step * (n_steps + 1))


def plan_bytes(n_steps: int) -> int:
    """An estimate of the peak memory (bytes) of planning alone: reference and schedule."""
    return int(BASELINE + OVERHEAD * 8 * (16 + 45) * (n_steps + 1))


def available_bytes() -> int | None:
    """The memory this process can still allocate (bytes), or None if nothing says."""
    limits = [_meminfo_available(), _address_space_left(), _cgroup_left()]
    known = [x for x in limits if x is not None]
    return min(known) if known else None


def check_fits(needed: int, what: str) -> None:
    """Raise :class:`RunError` with the estimate if ``needed`` bytes exceed what is available."""
    free = available_bytes()
    if free is not None and needed > free:
        raise RunError(
            f"{what} needs about {_size(needed)} of memory (estimated before starting), but "
            f"only {_size(free)} is available; use a shorter horizon or a coarser step"
        )


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _address_space_left() -> int | None:
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    used = 0
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                used = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        used = 0
    return max(0, soft - used)


def _cgroup_left() -> int | None:
    base = Path("/sys/fs/cgroup")
    try:
        limit = (base / "memory.max").read_text().strip()
        if limit == "max":
            return None
        current = int((base / "memory.current").read_text().strip())
        return max(0, int(limit) - current)
    except (OSError, ValueError):
        return None
