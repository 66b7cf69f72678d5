"""The time grid every plan and run lives on: ``t_k = k step``, ``k = 0..N = horizon / step``.

A schedule stores its grid, and a run must be on the same one; :class:`Grid` checks a horizon
and a step once (finite, positive, a whole number of steps, not more than :data:`MAX_STEPS`) and
hands out the times and the chunks that bound the memory of the chunked loops.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]

#: Grid points handled at once by the chunked loops (planning, hashing, gains): memory stays
#: bounded by this, not by the horizon.
CHUNK = 4096
#: The most grid steps a plan or a run takes: the trace keeps every step (about 1 kB each with
#: the schedule), so 10 million steps (2.8 hours at 1 kHz) is already about 10 GB.
MAX_STEPS = 10_000_000


@dataclass(frozen=True)
class Grid:
    """``N`` steps of ``step`` seconds; build one with :meth:`of`, which checks them."""

    n: int
    step: float

    @classmethod
    def of(cls, horizon: float, step: float) -> Grid:
        """The grid of ``horizon`` seconds in steps of ``step``, or an :class:`InputError`
        naming ``horizon`` or ``step`` and what was expected."""
        try:
            h, s = float(horizon), float(step)
        except (TypeError, ValueError):
            raise InputError(
                f"horizon, step: expected numbers, got {horizon!r}, {step!r}"
            ) from None
        if not np.isfinite(h) or h <= 0:
            raise InputError.about("horizon", f"expected a finite time > 0 s, got {horizon!r}")
        if not np.isfinite(s) or s <= 0:
            raise InputError.about("step", f"expected a finite time > 0 s, got {step!r}")
        check_steps(h / s, h, s)
        n = round(h / s)
        if n < 1 or abs(n * s - h) > 1e-9 * max(1.0, h):
            raise InputError.about(
                "step",
                f"{s:g} s does not divide the horizon {h:g} s into whole steps "
                f"({h / s:.6g} steps); choose a step such as {h / max(n, 1):g} s",
            )
        return cls(n, s)

    @property
    def t(self) -> Array:
        """The times ``t_k = k step`` (N + 1,)."""
        return times(self.n, self.step)

    @property
    def horizon(self) -> float:
        """``t_N = N step``."""
        return self.n * self.step


def times(n: int, step: float) -> Array:
    """The grid ``t_k = k * step``, ``k = 0..n``."""
    return np.asarray(np.arange(n + 1) * step, dtype=np.float64)


def time_grid(horizon: float, step: float) -> Array:
    """The checked grid's times ``t_k = k step`` (``Grid.of(horizon, step).t``)."""
    return Grid.of(horizon, step).t


def check_steps(n: float, horizon: float, step: float) -> None:
    """Refuse a grid of more than :data:`MAX_STEPS` steps (``n = horizon / step``)."""
    if n > MAX_STEPS:
        raise InputError.about(
            "step",
            f"{step:g} s makes {n:.3g} steps of the horizon {horizon:g} s, more than the "
            f"{MAX_STEPS:,} dqlqr runs (every step is kept, about 1 kB each); use a larger step "
            "or a shorter horizon",
        )


def chunks(n: int, size: int = CHUNK) -> Iterator[slice]:
    """Consecutive slices of ``size`` items covering ``range(n)``."""
    for lo in range(0, n, size):
        yield slice(lo, min(lo + size, n))
