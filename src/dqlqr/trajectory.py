r"""Reference trajectories: the desired pose :math:`\underline{h}_d(t)` and its time derivative.

A trajectory is anything that, for a batch of times ``t``, returns the unit dual quaternion
``h_d(t)`` and its exact derivative ``dh_d/dt``, both ``(..., 8)``. The planner needs nothing
else: ``A = H8-(h_d* dh_d)`` and ``c = -vec(h_d* dh_d)`` of the error dynamics (the paper's
Eq. (5)) follow from these two arrays. The poses must be sign-continuous in ``t`` (``h`` and
``-h`` are the same pose but give different errors).

To add a kind of trajectory, subclass :class:`Trajectory`, implement :meth:`Trajectory.sample`
and :meth:`Trajectory.describe`, and set :attr:`Trajectory.duration` if the trajectory is only
defined on ``[0, duration]``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import TrajectoryError

Array = NDArray[np.float64]

#: The centre of the paper's translation circle (Section IV), in metres.
PAPER_CENTER: tuple[float, float, float] = (0.99707, 0.1, 1.075)
#: The radius of the paper's translation motion, in metres.
PAPER_AMPLITUDE: float = 0.1


def as_times(t: ArrayLike, duration: float | None = None) -> Array:
    """Times as a float array, checked finite (and inside ``[0, duration]`` when given).

    Parameters
    ----------
    t
        A scalar or an array of times in seconds.
    duration
        If not None, every time must lie in ``[0, duration]`` (to ``1e-9`` relative).

    Raises
    ------
    TrajectoryError
        If a time is not finite or is outside the covered range.
    """
    arr = np.asarray(t, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise TrajectoryError("t: expected finite times in seconds, got NaN or inf")
    if duration is not None and arr.size:
        slack = 1e-9 * max(1.0, duration)
        lo, hi = float(arr.min()), float(arr.max())
        if lo < -slack or hi > duration + slack:
            raise TrajectoryError(
                f"t: the trajectory covers [0, {duration:g}] s, asked for times in "
                f"[{lo:g}, {hi:g}] s"
            )
    return arr


class Trajectory(ABC):
    """A reference trajectory ``t -> (h_d(t), dh_d/dt(t))``.

    Attributes
    ----------
    duration
        The trajectory is defined on ``[0, duration]`` seconds; ``None`` means every ``t``.
    """

    duration: float | None = None

    @abstractmethod
    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        """The desired pose and its time derivative at times ``t``.

        Parameters
        ----------
        t
            A scalar or an array of shape ``S`` of times in seconds.

        Returns
        -------
        h_d, dh_d
            Arrays of shape ``S + (8,)``: unit dual quaternions ``h_d(t)`` (sign-continuous in
            ``t``) and their exact time derivatives ``dh_d/dt``.
        """

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """A JSON-able description, stored in a schedule's metadata. Has a ``"kind"`` key."""

    def check_covers(self, horizon: float) -> None:
        """Raise :class:`TrajectoryError` if the trajectory does not cover ``[0, horizon]``."""
        if self.duration is not None and horizon > self.duration * (1 + 1e-9) + 1e-12:
            raise TrajectoryError(
                f"trajectory {self.describe().get('kind', type(self).__name__)!r} covers "
                f"[0, {self.duration:g}] s, shorter than the horizon {horizon:g} s"
            )


class PaperTrajectory(Trajectory):
    r"""The reference motion of the paper's Section IV, optionally moved and rotated.

    .. math::

        t_d(t) &= c + a\,(\cos \pi t,\ \cos \pi t,\ \sin \pi t), \\
        r_d(t) &= r_o \left(\cos\tfrac{\phi}{2} + \sin\tfrac{\phi}{2}\,\tfrac{v}{\|v\|}\right),
        \quad \phi = 0.25 \sin \pi t + \pi,\quad v = (\cos \pi t,\ \sin \pi t,\ \sin \pi t - 2), \\
        \underline{h}_d(t) &= r_d + \varepsilon \tfrac12 t_d r_d,

    with the paper's centre ``c = (0.99707, 0.1, 1.075)`` m, amplitude ``a = 0.1`` m and
    ``r_o = 1``. The derivative is the exact analytic one.

    Parameters
    ----------
    center
        The centre ``c`` (3,) of the translation motion in metres; move it to put the motion in
        another arm's workspace.
    amplitude
        The amplitude ``a`` in metres (the motion is scaled about ``center``).
    orientation_offset
        A unit quaternion ``r_o`` (4,), scalar first, **left**-multiplied onto the paper's
        orientation: the whole orientation motion is rotated by ``r_o`` about world axes
        (the translation is not rotated). Default identity.
    """

    def __init__(
        self,
        center: ArrayLike = PAPER_CENTER,
        amplitude: float = PAPER_AMPLITUDE,
        orientation_offset: ArrayLike = (1.0, 0.0, 0.0, 0.0),
    ) -> None:
        c = np.asarray(center, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise TrajectoryError(
                f"center: expected 3 finite coordinates in metres, got {np.asarray(center)!r}"
            )
        a = float(amplitude)
        if not np.isfinite(a) or a < 0:
            raise TrajectoryError(f"amplitude: expected a finite length >= 0 m, got {amplitude!r}")
        ro = np.asarray(orientation_offset, dtype=np.float64)
        if ro.shape != (4,) or not np.all(np.isfinite(ro)) or abs(np.linalg.norm(ro) - 1) > 1e-9:
            raise TrajectoryError(
                "orientation_offset: expected a unit quaternion [w, x, y, z], got "
                f"{np.asarray(orientation_offset)!r}"
            )
        self.center: Array = c
        self.amplitude: float = a
        self.orientation_offset: Array = ro
        self._offset = not np.array_equal(ro, dq.ONE[:4])

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        r"""``h_d(t)`` and its exact derivative, differentiating the formulas of the class.

        .. math::

            \dot t_d &= a \pi (-\sin \pi t, -\sin \pi t, \cos \pi t), \qquad
            \dot\phi = 0.25 \pi \cos \pi t, \qquad
            \dot v = \pi(-\sin \pi t, \cos \pi t, \cos \pi t), \\
            n &= v / \|v\|, \qquad \dot n = (\dot v - n\,(n \cdot \dot v)) / \|v\|, \\
            \dot r_d &= r_o \left(-\tfrac{\dot\phi}{2}\sin\tfrac{\phi}{2}
                + \tfrac{\dot\phi}{2}\cos\tfrac{\phi}{2}\, n
                + \sin\tfrac{\phi}{2}\,\dot n\right), \\
            \dot{\underline{h}}_d &= \dot r_d
                + \varepsilon \tfrac12 (\dot t_d r_d + t_d \dot r_d).
        """
        t = as_times(t)
        w = np.pi
        ct, st = np.cos(w * t), np.sin(w * t)
        zero = np.zeros_like(t)
        a = self.amplitude
        tq = np.stack([zero, *(self.center[i] + a * x for i, x in enumerate((ct, ct, st)))], -1)
        dtq = np.stack([zero, -a * w * st, -a * w * st, a * w * ct], -1)

        half = 0.5 * (0.25 * st + np.pi)
        dhalf = 0.5 * 0.25 * w * ct
        v = np.stack([ct, st, st - 2.0], -1)
        dv = w * np.stack([-st, ct, ct], -1)
        nv = np.linalg.norm(v, axis=-1, keepdims=True)  # >= 1: v_z = sin - 2 <= -1
        n = v / nv
        dn = (dv - n * np.sum(n * dv, axis=-1, keepdims=True)) / nv
        c2, s2 = np.cos(half)[..., None], np.sin(half)[..., None]
        r = np.concatenate([c2, s2 * n], -1)
        dr = np.concatenate([-s2 * dhalf[..., None], c2 * dhalf[..., None] * n + s2 * dn], -1)
        if self._offset:
            r = dq.qmul(self.orientation_offset, r)
            dr = dq.qmul(self.orientation_offset, dr)

        h = np.concatenate([r, 0.5 * dq.qmul(tq, r)], -1)
        dh = np.concatenate([dr, 0.5 * (dq.qmul(dtq, r) + dq.qmul(tq, dr))], -1)
        return h, dh

    def describe(self) -> dict[str, Any]:
        """``{"kind": "paper", "center": [...], "amplitude": a, "orientation_offset": [...]}``."""
        return {
            "kind": "paper",
            "center": [float(x) for x in self.center],
            "amplitude": self.amplitude,
            "orientation_offset": [float(x) for x in self.orientation_offset],
        }


class ConstantTrajectory(Trajectory):
    """Hold one pose: ``h_d(t) = h`` and ``dh_d/dt = 0`` (so ``A = 0`` and ``c = 0``).

    Parameters
    ----------
    pose
        A unit dual quaternion (8,).
    """

    def __init__(self, pose: ArrayLike) -> None:
        h = np.asarray(pose, dtype=np.float64)
        if h.shape != (8,) or not np.all(np.isfinite(h)) or not dq.is_unit(h, atol=1e-9):
            raise TrajectoryError(f"pose: expected a unit dual quaternion of shape (8,), got {h!r}")
        self.pose: Array = h

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        """``(h, 0)`` broadcast to ``shape(t) + (8,)``."""
        t = as_times(t)
        h = np.broadcast_to(self.pose, t.shape + (8,)).copy()
        return h, np.zeros_like(h)

    def describe(self) -> dict[str, Any]:
        """``{"kind": "constant", "pose": [...]}``."""
        return {"kind": "constant", "pose": [float(x) for x in self.pose]}


class FunctionTrajectory(Trajectory):
    """A trajectory from two batched callables ``h(t)`` and ``dh(t)``, both ``t -> (..., 8)``.

    Parameters
    ----------
    h, dh
        The pose and its exact time derivative; each is called with a float array of times
        and must return an array of shape ``t.shape + (8,)``.
    name
        A label for :meth:`describe` (the callables themselves cannot be stored).
    duration
        The covered time range ``[0, duration]``, or None for every ``t``.
    """

    def __init__(
        self,
        h: Callable[[Array], ArrayLike],
        dh: Callable[[Array], ArrayLike],
        name: str = "function",
        duration: float | None = None,
    ) -> None:
        self._h = h
        self._dh = dh
        self.name = name
        self.duration = duration

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        """``(h(t), dh(t))``, checked for shape."""
        t = as_times(t, self.duration)
        h = np.asarray(self._h(t), dtype=np.float64)
        dh = np.asarray(self._dh(t), dtype=np.float64)
        want = t.shape + (8,)
        if h.shape != want or dh.shape != want:
            raise TrajectoryError(
                f"trajectory {self.name!r}: h and dh must return shape {want}, "
                f"got {h.shape} and {dh.shape}"
            )
        return h, dh

    def describe(self) -> dict[str, Any]:
        """``{"kind": "function", "name": ..., "duration": ...}``."""
        return {"kind": "function", "name": self.name, "duration": self.duration}
