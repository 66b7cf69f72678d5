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

import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr import sign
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
        raise TrajectoryError.about("t", "expected finite times in seconds, got NaN or inf")
    if duration is not None and arr.size:
        slack = 1e-9 * max(1.0, duration)
        lo, hi = float(arr.min()), float(arr.max())
        if lo < -slack or hi > duration + slack:
            raise TrajectoryError.about(
                "t",
                f"the trajectory covers [0, {duration:g}] s, asked for times in [{lo:g}, {hi:g}] s",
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
            raise TrajectoryError.about(
                "center", f"expected 3 finite coordinates in metres, got {np.asarray(center)!r}"
            )
        a = float(amplitude)
        if not np.isfinite(a) or a < 0:
            raise TrajectoryError.about(
                "amplitude", f"expected a finite length >= 0 m, got {amplitude!r}"
            )
        ro = np.asarray(orientation_offset, dtype=np.float64)
        if ro.shape != (4,) or not np.all(np.isfinite(ro)) or abs(np.linalg.norm(ro) - 1) > 1e-9:
            raise TrajectoryError.about(
                "orientation_offset",
                f"expected a unit quaternion [w, x, y, z], got {np.asarray(orientation_offset)!r}",
            )
        self.center: Array = c
        self.amplitude: float = a
        self.orientation_offset: Array = ro
        self._offset = not np.array_equal(ro, dq.ONE[:4])

    @classmethod
    def starting_at(cls, pose: ArrayLike, amplitude: float = PAPER_AMPLITUDE) -> PaperTrajectory:
        r"""The paper's motion moved and turned so that it starts at ``pose`` (8,): another
        arm's home, say (``dqlqr simulate paper --robot NAME``).

        ``r_o = r_p r_d(0)^*`` turns the start orientation onto the pose's rotation ``r_p``, and
        ``c = t_p - a (1, 1, 0)`` puts ``t_d(0) = c + a (1, 1, 0)`` at its position ``t_p``.
        """
        h = np.asarray(pose, dtype=np.float64)
        if h.shape != (8,) or not np.all(np.isfinite(h)) or not dq.is_unit(h, atol=1e-9):
            raise TrajectoryError.about(
                "pose", f"expected a unit dual quaternion of shape (8,), got {h!r}"
            )
        r0 = cls().sample(0.0)[0][:4]
        offset = dq.qmul(h[:4], dq.qconj(r0))
        center = dq.translation(h) - amplitude * np.array([1.0, 1.0, 0.0])
        return cls(center, amplitude, offset / np.linalg.norm(offset))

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
            raise TrajectoryError.about(
                "pose", f"expected a unit dual quaternion of shape (8,), got {h!r}"
            )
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


#: The columns of a sampled reference file, in the order of :meth:`SampledTrajectory.from_file`.
SAMPLE_COLUMNS: tuple[str, ...] = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
#: Quaternion norms within this of one are normalised silently.
NORM_TOLERANCE = 1e-6
#: Norms within this of one (a file written with 3 or 4 decimals: 0.99996) are normalised too,
#: and :attr:`SampledTrajectory.renormalised` says how many and how far; further off is an error.
ROUNDED_NORM_TOLERANCE = 1e-3
#: The fewest rows: a not-a-knot cubic spline is a genuine cubic only from four points on (with
#: three it degenerates to one parabola, with two to a line), and ``dh_d/dt`` must be smooth.
MIN_ROWS = 4


class SampledTrajectory(Trajectory):
    r"""A reference from sampled poses: cubic splines through positions and orientations.

    Positions go through :class:`scipy.interpolate.CubicSpline` (not-a-knot), orientations
    through :class:`scipy.spatial.transform.RotationSpline` (a cubic in rotation vectors, with
    continuous angular rate and acceleration). At any ``t`` in the sampled range,

    .. math::

        \underline h_d = r + \varepsilon \tfrac12 p\, r, \qquad
        \dot r = \tfrac12 r\, \omega_b, \qquad
        \dot{\underline h}_d = \dot r + \varepsilon \tfrac12 (\dot p\, r + p\, \dot r),

    with ``omega_b`` the spline's angular rate (scipy gives it in the body frame, ``r* dr/dt =
    omega_b / 2``) and ``dp/dt`` the position spline's derivative: the exact derivative of the
    spline pose, not a finite difference.

    **Signs.** ``q`` and ``-q`` are the same rotation, so each row's sign is arbitrary. The
    samples are made sign-continuous (each row flipped so that its dot product with the previous
    row is >= 0) and the first row's sign is then fixed: on the side of ``sign_reference`` when
    one is given and not 90 degrees away from it (``|dot| > 1e-9``), else so that its first
    component of magnitude > 1e-9 (``qw``, then ``qx``, ...) is positive. So flipping the sign of
    any rows changes nothing. The interpolated quaternion takes the sign of the nearest sample.

    Parameters
    ----------
    t
        Sample times ``(n,)`` in seconds, finite and strictly increasing, ``n >= 4``, the first
        ``<= 0``; the trajectory is defined on ``[0, t[-1]]``.
    position
        Tool positions ``(n, 3)`` in metres.
    orientation
        Unit quaternions ``(n, 4)`` ``[qw, qx, qy, qz]`` (scalar first); norms within ``1e-6`` of
        one are normalised, and so are norms within ``1e-3`` (rounded files), which
        :attr:`renormalised` records ``(rows, worst row index, its norm)``; others are refused.
    source
        Where the samples come from (a file name), for :meth:`describe` and error messages.
    sign_reference
        Optional quaternion ``(4,)`` or pose ``(8,)`` whose side the first sample is put on
        (e.g. the robot's start pose, so that the controller turns the short way).
    kind
        The ``"kind"`` of :meth:`describe` (``"csv"``, ``"npz"`` or ``"samples"``).
    header_lines
        Lines before the first row in ``source`` (1 for a CSV header): error messages then
        give the file's line number too.

    Raises
    ------
    TrajectoryError
        Naming ``source``, the row and what was expected.
    """

    def __init__(
        self,
        t: ArrayLike,
        position: ArrayLike,
        orientation: ArrayLike,
        *,
        source: str = "samples",
        sign_reference: ArrayLike | None = None,
        kind: str = "samples",
        header_lines: int | None = None,
    ) -> None:
        from scipy.interpolate import CubicSpline
        from scipy.spatial.transform import Rotation, RotationSpline

        self.source = source
        self.kind = kind
        self._header_lines = header_lines
        tt = self._array(t, "t", 1)
        n = tt.shape[0]
        p = self._array(position, "position", 2, n, 3)
        q = self._array(orientation, "orientation", 2, n, 4)
        if n < MIN_ROWS:
            raise TrajectoryError(
                f"{source}: {n} row{'s' if n != 1 else ''}, expected at least {MIN_ROWS} (a cubic "
                "spline through positions and orientations needs four points)"
            )
        for name, arr in (("t", tt[:, None]), ("x, y, z", p), ("qw, qx, qy, qz", q)):
            bad = ~np.all(np.isfinite(arr), axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise TrajectoryError(
                    f"{self._row(i)}: {name} must be finite numbers, got "
                    f"{_fmt_row(arr[i])} (NaN or infinity)"
                )
        steps = np.diff(tt)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise TrajectoryError(
                f"{self._row(i)}: t = {float(tt[i])!r} s is not greater than the previous row's "
                f"t = {float(tt[i - 1])!r} s; expected strictly increasing times"
            )
        if tt[0] > 0.0:
            raise TrajectoryError(
                f"{source}: the first row is at t = {float(tt[0])!r} s, expected t <= 0 so that "
                "the reference covers [0, horizon]"
            )
        norms = np.linalg.norm(q, axis=1)
        deviation = np.abs(norms - 1.0)
        off = deviation > ROUNDED_NORM_TOLERANCE
        if off.any():
            i = int(np.flatnonzero(off)[0])
            raise TrajectoryError(
                f"{self._row(i)}: quaternion [qw, qx, qy, qz] = {_fmt_row(q[i])} has norm "
                f"{norms[i]:.9g}, expected a unit quaternion (norm within "
                f"{ROUNDED_NORM_TOLERANCE:g} of 1, as rounded values have it: those are "
                "normalised)"
            )
        rounded = deviation > NORM_TOLERANCE
        worst = int(np.argmax(deviation))
        #: ``(rows, worst row, its norm)`` of the quaternions normalised from further than
        #: :data:`NORM_TOLERANCE` off, or None.
        self.renormalised: tuple[int, int, float] | None = (
            (int(rounded.sum()), worst, float(norms[worst])) if rounded.any() else None
        )
        q = q / norms[:, None]
        q = sign.continuous_rows(q, sign_reference)

        self.times: Array = tt
        self.positions: Array = p
        self.orientations: Array = q
        self.duration = float(tt[-1])
        for a in (self.times, self.positions, self.orientations):
            a.setflags(write=False)
        self._position = CubicSpline(tt, p, axis=0)
        self._velocity = self._position.derivative()
        self._rotation = RotationSpline(tt, Rotation.from_quat(q[:, [1, 2, 3, 0]]))

    @classmethod
    def from_file(
        cls, path: str | os.PathLike[str], *, sign_reference: ArrayLike | None = None
    ) -> SampledTrajectory:
        """Read a reference from a CSV file or an ``.npz`` archive (chosen by the suffix).

        A CSV has the header ``t,x,y,z,qw,qx,qy,qz`` (any order of those eight names, nothing
        else) and one row of numbers per sample; an ``.npz`` holds the same names as 1-d arrays
        of one length. Units: seconds, metres; quaternions scalar first.

        Raises
        ------
        TrajectoryError
            Naming the file: missing or unreadable, a missing or unknown column, a cell that
            is not a number, and everything the constructor refuses.
        """
        p = Path(path)
        if not p.exists():
            raise TrajectoryError(f"{p}: reference file not found")
        if not p.is_file():
            raise TrajectoryError(f"{p}: is not a file (expected a .csv or .npz reference)")
        if p.suffix.lower() == ".npz":
            cols = _read_npz_columns(p)
            kind, header = "npz", None
        else:
            cols = _read_csv_columns(p)
            kind, header = "csv", 1
        return cls(
            cols["t"],
            np.stack([cols["x"], cols["y"], cols["z"]], axis=1),
            np.stack([cols["qw"], cols["qx"], cols["qy"], cols["qz"]], axis=1),
            source=str(p),
            sign_reference=sign_reference,
            kind=kind,
            header_lines=header,
        )

    def _array(self, a: ArrayLike, name: str, ndim: int, *shape: int) -> Array:
        try:
            arr = np.array(a, dtype=np.float64)
        except (TypeError, ValueError):
            raise TrajectoryError(f"{self.source}: {name}: expected numbers") from None
        want = shape if shape else None
        if arr.ndim != ndim or (want is not None and arr.shape != want):
            expect = f"shape {want}" if want else f"{ndim} dimension(s)"
            raise TrajectoryError(f"{self.source}: {name}: expected {expect}, got {arr.shape}")
        return arr

    def _row(self, i: int) -> str:
        line = "" if self._header_lines is None else f", line {i + 1 + self._header_lines}"
        return f"{self.source}: row {i + 1}{line}"

    def sample(self, t: ArrayLike) -> tuple[Array, Array]:
        """``h_d(t)`` and its exact (spline) derivative; ``t`` must lie in ``[0, duration]``."""
        tt = as_times(t, self.duration)
        flat = np.clip(tt.reshape(-1), self.times[0], self.times[-1])
        p = self._position(flat)
        dp = self._velocity(flat)
        rq = self._rotation(flat).as_quat()
        r = np.ascontiguousarray(rq[:, [3, 0, 1, 2]])
        # the sign of the nearest (sign-continuous) sample
        i = np.clip(np.searchsorted(self.times, flat), 1, self.times.size - 1)
        nearer_left = flat - self.times[i - 1] <= self.times[i] - flat
        nearest = np.where(nearer_left, i - 1, i)
        r *= np.where(np.sum(r * self.orientations[nearest], axis=1) < 0.0, -1.0, 1.0)[:, None]
        w = np.asarray(self._rotation(flat, 1), dtype=np.float64).reshape(-1, 3)
        zero = np.zeros((flat.size, 1))
        dr = 0.5 * dq.qmul(r, np.concatenate([zero, w], axis=1))
        pq = np.concatenate([zero, p], axis=1)
        dpq = np.concatenate([zero, dp], axis=1)
        h = np.concatenate([r, 0.5 * dq.qmul(pq, r)], axis=1)
        dh = np.concatenate([dr, 0.5 * (dq.qmul(dpq, r) + dq.qmul(pq, dr))], axis=1)
        return h.reshape(tt.shape + (8,)), dh.reshape(tt.shape + (8,))

    def describe(self) -> dict[str, Any]:
        """``{"kind": "csv" | "npz" | "samples", "path": ..., "rows": n, "duration": t_n}``."""
        return {
            "kind": self.kind,
            "path": self.source,
            "rows": int(self.times.size),
            "duration": self.duration,
        }


def _fmt_row(a: Array) -> str:
    return "[" + ", ".join(f"{float(x):.9g}" for x in a) + "]"


def _read_csv_columns(path: Path) -> dict[str, Array]:
    """The eight columns of a reference CSV, as spreadsheets, numpy and pandas write them.

    Read: a UTF-8 byte-order mark (spreadsheets), ``np.savetxt``'s header behind ``# `` (and
    other ``#`` comment lines), a leading index column with an empty name (pandas'
    ``to_csv``), and ``,``, ``;``, tab or space separators (the header's decides; with ``;``,
    a decimal comma ``0,5`` is read as ``0.5``). Refused with the actual problem: UTF-16 text,
    a file of another kind (an ``.npz``, a trace, ...), a header that is not the eight names.
    """
    try:
        raw = path.read_bytes()
    except PermissionError as exc:
        raise TrajectoryError(f"{path}: cannot read the reference file ({exc.strerror})") from None
    except OSError as exc:
        raise TrajectoryError(f"{path}: cannot read the reference file ({exc})") from None
    expected = ",".join(SAMPLE_COLUMNS)
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise TrajectoryError(
            f"{path}: is UTF-16 text (a spreadsheet's 'Unicode text' export?); expected a CSV in "
            f"UTF-8 with the header {expected}"
        )
    try:
        text = raw.decode("utf-8-sig")  # drops a byte-order mark
    except UnicodeDecodeError:
        from dqlqr.files import what_is

        kind = what_is(path)
        if kind == "a binary file":
            kind = "not a text CSV file (not UTF-8)"
        else:
            kind = f"is {kind}, not a CSV reference"
        raise TrajectoryError(
            f"{path}: {kind}; expected the header {expected} and rows of numbers"
        ) from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if not lines:
        raise TrajectoryError(f"{path}: empty file, expected the header {expected}")
    head = lines[0][1]
    if head.lstrip().startswith("#"):  # np.savetxt's header: "# t,x,y,..."
        head = head.lstrip().lstrip("#").strip()
    lines = [(n, line) for n, line in lines[1:] if not line.lstrip().startswith("#")]
    sep = _separator(head)
    header = [c.strip().strip('"').strip("'") for c in _split(head, sep)]
    skip = 0
    if len(header) == len(SAMPLE_COLUMNS) + 1 and header[0] in ("", "Unnamed: 0", "index"):
        skip = 1  # pandas' index column
    if len(header) == 1 and len(header[0].split()) == 1 and header[0] not in SAMPLE_COLUMNS:
        raise TrajectoryError(
            f"{path}: the header {header[0]!r} is one field, not eight names; expected the header "
            f"{expected} separated by commas (or ;, tab)"
        )
    index = _columns(path, header[skip:])
    data = np.empty((len(lines), len(SAMPLE_COLUMNS)))
    for k, (line, row_text) in enumerate(lines):
        row = _split(row_text, sep)
        if len(row) != len(header):
            hint = ""
            if sep != "," and len(row) == 1 and "," in row_text:
                hint = f"; the header is separated by {_SEP_NAMES[sep]} but this row by commas"
            raise TrajectoryError(
                f"{path}: row {k + 1}, line {line}: {len(row)} fields, expected {len(header)} "
                f"({','.join(header)}){hint}"
            )
        row = row[skip:]
        for j, name in enumerate(SAMPLE_COLUMNS):
            cell = row[index[name]].strip().strip('"')
            if sep == ";" and cell.count(",") == 1 and "." not in cell:
                cell = cell.replace(",", ".")  # a decimal comma
            try:
                data[k, j] = float(cell)
            except ValueError:
                raise TrajectoryError(
                    f"{path}: row {k + 1}, line {line}: {name} = {cell!r} is not a number"
                ) from None
    return {name: data[:, j] for j, name in enumerate(SAMPLE_COLUMNS)}


_SEP_NAMES = {",": "commas", ";": "semicolons", "\t": "tabs", " ": "spaces"}


def _separator(header: str) -> str:
    """The field separator the header line uses: the first of ``, ; tab`` in it, else spaces."""
    for sep in (",", ";", "\t"):
        if sep in header:
            return sep
    return " "


def _split(line: str, sep: str) -> list[str]:
    if sep == " ":
        return line.split()
    import csv

    return next(csv.reader([line], delimiter=sep))


def _columns(path: Path, header: list[str]) -> dict[str, int]:
    """Map each of :data:`SAMPLE_COLUMNS` to its position in ``header``; refuse others."""
    import difflib

    expected = ",".join(SAMPLE_COLUMNS)
    for name in header:
        if name not in SAMPLE_COLUMNS:
            lower = name.lower()
            close = (
                [lower]
                if lower in SAMPLE_COLUMNS
                else difflib.get_close_matches(lower, SAMPLE_COLUMNS, n=1, cutoff=0.5)
            )
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TrajectoryError(
                f"{path}: unknown column {name!r}{hint}; expected the header {expected}"
            )
    dup = sorted({n for n in header if header.count(n) > 1})
    if dup:
        raise TrajectoryError(f"{path}: column {dup[0]!r} appears twice; expected {expected}")
    missing = [n for n in SAMPLE_COLUMNS if n not in header]
    if missing:
        raise TrajectoryError(
            f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"expected the header {expected}"
        )
    return {n: header.index(n) for n in SAMPLE_COLUMNS}


def _read_npz_columns(path: Path) -> dict[str, Array]:

    from dqlqr.files import read_npz

    expected = ", ".join(SAMPLE_COLUMNS)
    z = read_npz(
        path,
        label=str(path),
        kind="reference",
        required=SAMPLE_COLUMNS,
        error=TrajectoryError,
        hint=f"; expected the arrays {expected}",
    )
    cols = {n: np.asarray(z[n]) for n in SAMPLE_COLUMNS}
    n = cols["t"].shape
    for name, a in cols.items():
        if a.dtype.kind not in "fiu":
            raise TrajectoryError(f"{path}: array {name!r} must hold numbers, got dtype {a.dtype}")
        if a.ndim != 1 or a.shape != n:
            raise TrajectoryError(
                f"{path}: array {name!r} has shape {a.shape}, expected 1-d arrays of one length "
                f"(t has {n})"
            )
    return {name: np.asarray(a, dtype=np.float64) for name, a in cols.items()}
