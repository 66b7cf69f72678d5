r"""A reference that arrives as it goes: pose samples appended, served through the CSV spline.

:class:`StreamingReference` takes ``(t, position, orientation)`` samples as they arrive (a
teleoperator's hand, an online planner, a moving target) and serves ``h_d(t)``, ``dh_d/dt`` by
the same splines as a CSV reference (:class:`dqlqr.trajectory.SampledTrajectory`: a not-a-knot
cubic through positions, scipy's ``RotationSpline`` through orientations) over the samples it
keeps. It refuses to be asked beyond its newest sample (or before its oldest kept one): a
receding-horizon plan (:mod:`dqlqr.planner.receding`) asks only ``W`` ahead, so the samples need
only be ``W`` ahead of the arm.

Near the newest sample the spline's end condition is not the one the full recording would
give, so the reference there moves a little as samples arrive; samples 0.1 s ahead of a
window's end make it negligible (``tests/test_receding.py``: windows of 0.5 s planned on a
stream fed 0.1 s ahead are within 7.7e-10 of those planned on the whole recording).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import sign
from dqlqr.errors import TrajectoryError
from dqlqr.trajectory import (
    MIN_ROWS,
    NORM_TOLERANCE,
    ROUNDED_NORM_TOLERANCE,
    SampledTrajectory,
    Trajectory,
)

Array = NDArray[np.float64]


class StreamingReference(Trajectory):
    """Pose samples appended as they arrive (module docstring).

    Parameters
    ----------
    keep
        The most samples kept (the oldest are dropped); None keeps them all.
    source
        A name for messages and :meth:`describe`.
    sign_reference
        A quaternion (4,) or pose (8,) whose side the first sample is put on, as a CSV
        reference's ``sign = "start"``; None: its first component of magnitude > 1e-9 positive.

    Attributes
    ----------
    duration
        The newest sample's time (the reference covers ``[oldest kept, duration]``); None before
        :data:`~dqlqr.trajectory.MIN_ROWS` samples.
    """

    def __init__(
        self,
        *,
        keep: int | None = None,
        source: str = "stream",
        sign_reference: ArrayLike | None = None,
    ) -> None:
        if keep is not None and not (isinstance(keep, int) and keep >= MIN_ROWS):
            raise TrajectoryError.about("keep", f"expected a whole number >= {MIN_ROWS}")
        self.keep, self.source = keep, source
        self._sign_reference = sign_reference
        self._t: list[float] = []
        self._p: list[Array] = []
        self._q: list[Array] = []
        self._spline: SampledTrajectory | None = None
        self._t0 = 0.0
        self.duration = None
        # appended on one thread while a live loop samples on another (dqlqr.live.run)
        self._lock = threading.RLock()

    def __len__(self) -> int:
        return len(self._t)

    def append(self, t: float, position: ArrayLike, orientation: ArrayLike) -> None:
        """Add the sample at time ``t`` (s, later than the last): position (3,) m, unit
        quaternion (4,) ``[qw, qx, qy, qz]`` (put on the side of the previous sample; a norm
        within ``1e-3`` of 1, as rounded values have it, is normalised, as a CSV's rows are).

        Raises
        ------
        TrajectoryError
            With ``key`` ``"t"``, ``"position"`` or ``"orientation"``, ``value`` and
            ``expected``: a time not after the last one, a value of the wrong shape or type or
            not finite, an orientation that is not a unit quaternion (a zero one, say).
        """
        with self._lock:
            self._append(t, position, orientation)

    def _append(self, t: float, position: ArrayLike, orientation: ArrayLike) -> None:
        tt = self._value(t, (), "t", "a time in seconds")
        p = self._value(position, (3,), "position", "3 finite numbers (m)")
        q = self._value(orientation, (4,), "orientation", "a unit quaternion [qw, qx, qy, qz]")
        norm = float(np.linalg.norm(q))
        if not abs(norm - 1.0) <= ROUNDED_NORM_TOLERANCE:
            expected = (
                f"a unit quaternion [qw, qx, qy, qz] (norm within {ROUNDED_NORM_TOLERANCE:g} of 1)"
            )
            raise TrajectoryError(
                f"{self.source}: sample at t = {tt!r} s: orientation {q.tolist()} has norm "
                f"{norm:.6g}, expected {expected}",
                key="orientation",
                value=q.tolist(),
                expected=expected,
            )
        if abs(norm - 1.0) > NORM_TOLERANCE:  # rounded values, as a CSV's rows
            q = q / norm
        if self._t and tt <= self._t[-1]:
            raise TrajectoryError(
                f"{self.source}: sample at t = {tt!r} s is not after the last one "
                f"({self._t[-1]!r} s); expected increasing times"
            )
        if self._q and float(np.dot(q, self._q[-1])) < 0.0:
            q = -q  # sign-continuous, so that the kept window's first sign never flips
        elif not self._q:  # the first: as a CSV's first row (sign.continuous_rows)
            q = sign.continuous_rows(q[None], self._sign_reference)[0]
        self._t.append(tt)
        self._p.append(p)
        self._q.append(q)
        if self.keep is not None and len(self._t) > self.keep:
            del self._t[0], self._p[0], self._q[0]
        self._spline = None
        if len(self._t) >= MIN_ROWS:
            self.duration = self._t[-1]

    def _value(self, value: Any, shape: tuple[int, ...], key: str, expected: str) -> Any:
        """``value`` as finite floats of ``shape`` (a float for ``()``), else the error naming
        ``key``, what came and what was ``expected``."""
        try:
            v = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            v = None
        if v is None or v.shape != shape or not np.isfinite(v).all():
            raise TrajectoryError(
                f"{self.source}: sample {key}: expected {expected}, got {value!r}",
                key=key,
                value=value,
                expected=expected,
            )
        return float(v) if shape == () else v

    def _current(self) -> SampledTrajectory:
        if self._spline is None:
            if len(self._t) < MIN_ROWS:
                raise TrajectoryError(
                    f"{self.source}: {len(self._t)} samples so far, the spline needs {MIN_ROWS}"
                )
            t = np.array(self._t)
            q = sign.continuous_rows(np.array(self._q), self._q[0])
            self._t0 = float(t[0])
            # the CSV spline on times from the first kept sample (it starts at 0)
            self._spline = SampledTrajectory(
                t - self._t0, np.array(self._p), q, source=self.source, sign_reference=q[0]
            )
        return self._spline

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        """``h_d(t)``, ``dh_d/dt(t)`` inside ``[oldest kept, newest]``.

        Raises
        ------
        TrajectoryError
            Naming the newest (or oldest) sample, for a time outside.
        """
        with self._lock:
            spline = self._current()
            lo, hi, t0 = self._t[0], self._t[-1], self._t0
        tt = np.asarray(t, dtype=np.float64)
        if tt.size and (float(tt.max()) > hi + 1e-9 * max(1.0, hi) or float(tt.min()) < lo - 1e-9):
            raise TrajectoryError.about(
                "t",
                f"{self.source} has samples for [{lo:g}, {hi:g}] s, asked for "
                f"[{float(tt.min()):g}, {float(tt.max()):g}] s (not arrived yet, or dropped)",
            )
        return spline.sample(np.clip(tt - t0, 0.0, hi - t0))

    def describe(self) -> dict[str, Any]:
        """``{"kind": "stream", "source", "samples", "first", "last"}``."""
        with self._lock:
            return {
                "kind": "stream",
                "source": self.source,
                "samples": len(self._t),
                "first": self._t[0] if self._t else None,
                "last": self._t[-1] if self._t else None,
            }
