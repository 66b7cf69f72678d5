r"""The weights of the cost function, Eq. (6): ``S``, ``Q(t)`` and ``R(t)``.

.. math::

    F = \tfrac12 e(t_f)^T S e(t_f) + \tfrac12 \int_{t_0}^{t_f} (e^T Q e + u^T R u)\, dt,
    \qquad S \ge 0,\ Q(t) \ge 0,\ R(t) > 0.

A weight is written as one of (the *spec* accepted by :func:`as_weight`, and returned by
:meth:`TimeMatrix.describe`):

- a number ``w``: the matrix ``w I8``;
- a list of 8 numbers: the diagonal matrix with that diagonal;
- a list of 8 lists of 8 numbers: the full (symmetric) matrix;
- a list of ``(t, value)`` pairs, each ``value`` one of the three forms above: knots of a
  piecewise linear function of time, constant before the first and after the last knot.

The forms cannot be confused: a knot list is a list whose items are all pairs whose first
item is a number (the time); a diagonal is a flat list of 8 numbers; a full matrix is 8 rows of
8 numbers (a row has 8 items, never 2). So the scenario line
``q = [[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]]`` is three knots of scalar values.

Definiteness is checked at the knots only: between two knots the weight is the convex
combination ``(1 - w) M_0 + w M_1`` (``0 <= w <= 1``), and a convex combination of symmetric
positive (semi-)definite matrices is again positive (semi-)definite, so ``R(t) > 0`` and
``Q(t) >= 0`` hold at every ``t`` when they hold at every knot.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Real
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError, WeightsError

Array = NDArray[np.float64]

#: What :func:`as_weight` accepts (see the module docstring for the rules).
WeightSpec: TypeAlias = "float | Sequence[Any] | NDArray[Any] | TimeMatrix"

_SYM_RTOL = 1e-10
_EIG_RTOL = 1e-12


def _scale(m: Array) -> float:
    return max(1.0, float(np.abs(m).max()))


def _compact(m: Array) -> float | list[float] | list[list[float]]:
    """The shortest spec of an 8x8 matrix: a scalar, a diagonal, or the full rows."""
    d = np.diag(m)
    if np.array_equal(m, np.diag(d)):
        if np.all(d == d[0]):
            return float(d[0])
        return [float(x) for x in d]
    return [[float(x) for x in row] for row in m]


class TimeMatrix:
    r"""A symmetric positive semi-definite 8x8 weight, constant or piecewise linear in time.

    With knots ``(t_i, M_i)``, ``t_0 < t_1 < ...``:

    .. math::

        M(t) = (1 - w) M_i + w M_{i+1}, \quad w = \frac{t - t_i}{t_{i+1} - t_i}
        \quad (t_i \le t \le t_{i+1}),

    and ``M(t) = M_0`` before the first knot, the last value after the last one.

    Parameters
    ----------
    times
        Knot times ``(K,)``, finite and strictly increasing. ``K = 1`` is a constant weight.
    values
        Knot values ``(K, 8, 8)``, each symmetric (to ``1e-10`` relative; stored symmetrised),
        finite and positive semi-definite.
    name
        The weight's name in error messages (``"q"``, ``"r"``, ``"s"``).

    Raises
    ------
    WeightsError
        Naming the weight and what was expected.
    """

    def __init__(self, times: ArrayLike, values: ArrayLike, name: str = "weight") -> None:
        self.name = name
        try:
            t = np.asarray(times, dtype=np.float64)
            v = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise WeightsError.about(
                name, f"knot times and values must be numbers ({exc})"
            ) from None
        if t.ndim != 1 or t.size == 0:
            raise WeightsError.about(
                name, f"expected a 1-d array of knot times, got shape {t.shape}"
            )
        if v.shape != (t.size, 8, 8):
            raise WeightsError.about(
                name, f"expected knot values of shape ({t.size}, 8, 8), got {v.shape}"
            )
        if not np.all(np.isfinite(t)):
            raise WeightsError.about(name, f"knot times must be finite, got {t.tolist()}")
        if t.size > 1 and not np.all(np.diff(t) > 0):
            raise WeightsError.about(
                name, f"knot times must be strictly increasing, got {t.tolist()}"
            )
        for ti, m in zip(t, v, strict=True):
            where = "" if t.size == 1 else f" at the knot t = {ti:g} s"
            if not np.all(np.isfinite(m)):
                raise WeightsError.about(name, f"expected finite values{where}, got NaN or inf")
            asym = float(np.abs(m - m.T).max())
            if asym > _SYM_RTOL * _scale(m):
                raise WeightsError.about(
                    name,
                    f"expected a symmetric 8x8 matrix{where}, but |M - M^T| reaches {asym:.3g}",
                )
        v = 0.5 * (v + np.swapaxes(v, -1, -2))
        eig = np.linalg.eigvalsh(v)
        for ti, e in zip(t, eig, strict=True):
            if e[0] < -_EIG_RTOL * max(1.0, float(np.abs(e).max())):
                where = "" if t.size == 1 else f" at the knot t = {ti:g} s"
                raise WeightsError.about(
                    name,
                    f"expected a positive semi-definite matrix (a weight >= 0){where}, "
                    f"but its smallest eigenvalue is {e[0]:.6g}",
                )
        t.setflags(write=False)
        v.setflags(write=False)
        self.times: Array = t
        self.values: Array = v
        self._eig_min = np.asarray(eig[:, 0], dtype=np.float64)
        self._eig_max = np.asarray(eig[:, -1], dtype=np.float64)
        # the knots' diagonals when every knot is diagonal, and their one value when every
        # knot is a multiple of I (the paper's weights); else None
        diagonal = np.diagonal(v, axis1=1, axis2=2)
        self._diagonal: Array | None = None
        self._scalar: Array | None = None
        if np.array_equal(v, diagonal[:, :, None] * np.eye(8)):
            self._diagonal = np.ascontiguousarray(diagonal)
            if np.all(diagonal == diagonal[:, :1]):
                self._scalar = np.ascontiguousarray(diagonal[:, 0])

    @classmethod
    def constant(cls, value: ArrayLike, name: str = "weight") -> TimeMatrix:
        """A constant weight from a scalar, an 8-vector (diagonal) or an 8x8 matrix."""
        return cls([0.0], _matrix(value, name)[None], name=name)

    @property
    def is_constant(self) -> bool:
        """Whether the weight does not depend on time (a single knot, or all knots equal)."""
        return bool(np.all(self.values == self.values[0]))

    def require_positive_definite(self, name: str | None = None) -> None:
        """Raise :class:`WeightsError` unless every knot value is positive definite.

        "Positive definite" is numerical: the smallest eigenvalue must exceed ``1e-12`` times
        the largest, so that the inverse is well defined in floating point.
        """
        name = self.name if name is None else name
        for ti, lo, hi in zip(self.times, self._eig_min, self._eig_max, strict=True):
            if not lo > _EIG_RTOL * hi or not lo > 0:
                where = "" if self.times.size == 1 else f" at the knot t = {ti:g} s"
                raise WeightsError.about(
                    name,
                    f"expected a symmetric positive definite matrix (R(t) > 0 in "
                    f"Eq. (6), e.g. r = 0.001){where}, but its smallest eigenvalue is {lo:.6g}",
                )

    def at(self, t: ArrayLike) -> Array:
        """The weight at times ``t`` (scalar or shape ``S``), as ``S + (8, 8)``."""
        tt = self._times_of(t)
        if self.times.size == 1:
            return np.broadcast_to(self.values[0], tt.shape + (8, 8)).copy()
        return self._interpolate(self.values, tt)

    def quadratic(self, t: ArrayLike, x: ArrayLike) -> Array:
        r"""The quadratic forms ``x_k^T M(t_k) x_k`` (K,) of the vectors ``x`` (K, 8) at ``t`` (K,).

        Equal to ``einsum("ki,kij,kj->k", x, self.at(t), x)`` up to rounding, without the
        ``(K, 8, 8)`` array when it can: a constant weight is one matrix, a diagonal one (every
        knot diagonal) is its interpolated diagonal, ``sum_i M_ii(t_k) x_{k,i}^2``, and a
        multiple of the identity (every knot, as the paper's) ``m(t_k) ||x_k||^2``.
        """
        tt = self._times_of(t)
        xx = np.asarray(x, dtype=np.float64)
        if xx.shape != tt.shape + (8,) or tt.ndim != 1:
            raise InputError.about(
                self.name, f"expected times (K,) and vectors (K, 8), got {tt.shape} and {xx.shape}"
            )
        one = self.times.size == 1
        if self._scalar is not None:
            scale = self._scalar[0] if one else self._interpolate(self._scalar, tt)
            out: Array = np.einsum("ki,ki->k", xx, xx) * scale
            return out
        if self._diagonal is not None:
            squares = xx * xx
            if one:
                return np.asarray(squares @ self._diagonal[0], dtype=np.float64)
            return np.einsum("ki,ki->k", squares, self._interpolate(self._diagonal, tt))
        if one:
            return np.einsum("ki,ij,kj->k", xx, self.values[0], xx)
        return np.einsum("ki,kij,kj->k", xx, self._interpolate(self.values, tt), xx)

    def _times_of(self, t: ArrayLike) -> Array:
        tt = np.asarray(t, dtype=np.float64)
        if not np.all(np.isfinite(tt)):
            raise InputError.about(self.name, "times must be finite, got NaN or inf")
        return tt

    def _interpolate(self, knots: Array, tt: Array) -> Array:
        """``knots`` (K, ...) interpolated piecewise linearly at ``tt`` (two knots or more)."""
        k = self.times.size
        i = np.clip(np.searchsorted(self.times, tt, side="right") - 1, 0, k - 2)
        t0, t1 = self.times[i], self.times[i + 1]
        w = np.clip((tt - t0) / (t1 - t0), 0.0, 1.0).reshape(tt.shape + (1,) * (knots.ndim - 1))
        # (1 - w) M0 + w M1 is exact at both knots, unlike M0 + w (M1 - M0)
        out: Array = (1.0 - w) * knots[i] + w * knots[i + 1]
        return out

    def describe(self) -> float | list[Any]:
        """The shortest spec that :func:`as_weight` turns back into this weight (JSON-able)."""
        if self.times.size == 1:
            return _compact(self.values[0])
        return [[float(ti), _compact(m)] for ti, m in zip(self.times, self.values, strict=True)]

    def __repr__(self) -> str:
        return f"TimeMatrix({self.describe()!r}, name={self.name!r})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TimeMatrix):
            return NotImplemented
        return bool(
            np.array_equal(self.times, other.times) and np.array_equal(self.values, other.values)
        )

    __hash__ = None  # type: ignore[assignment]


def _is_number(x: object) -> bool:
    return isinstance(x, Real | np.floating | np.integer) and not isinstance(x, bool | np.bool_)


def _matrix(value: Any, name: str) -> Array:
    """An 8x8 matrix from a scalar, an 8-vector or an 8x8 nested list."""
    if isinstance(value, bool | np.bool_ | str | bytes):
        raise WeightsError.about(
            name, f"expected a number, 8 numbers (diagonal) or 8x8 numbers, got {value!r}"
        )
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise WeightsError.about(
            name, f"expected a number, 8 numbers (diagonal) or 8x8 numbers, got {value!r}"
        ) from None
    if m.ndim == 0:
        return np.diag(np.full(8, float(m)))
    if m.shape == (8,):
        return np.diag(m)
    if m.shape == (8, 8):
        return m
    hint = "" if "knot" in name else "; time knots are written [[t, value], ...]"
    raise WeightsError.about(
        name, f"expected a number, 8 numbers (diagonal) or 8x8 numbers, got shape {m.shape}{hint}"
    )


def _is_knots(spec: Any) -> bool:
    if isinstance(spec, np.ndarray):
        return spec.ndim == 2 and spec.shape[1] == 2
    if not isinstance(spec, Sequence) or isinstance(spec, str | bytes) or len(spec) == 0:
        return False
    return all(
        isinstance(k, Sequence | np.ndarray)
        and not isinstance(k, str | bytes)
        and len(k) == 2
        and _is_number(k[0])
        for k in spec
    )


def as_weight(spec: WeightSpec, name: str) -> TimeMatrix:
    """Parse a weight spec (see the module docstring) into a :class:`TimeMatrix`.

    Parameters
    ----------
    spec
        A number, 8 numbers, 8x8 numbers, a list of ``(t, value)`` knots, or a
        :class:`TimeMatrix` (returned as is).
    name
        The weight's name for error messages.

    Raises
    ------
    WeightsError
        If the spec has none of the forms, or the matrices are not symmetric, finite and
        positive semi-definite, or the knot times are not finite and strictly increasing.
    """
    if isinstance(spec, TimeMatrix):
        return spec
    if _is_knots(spec):
        knots: list[Any] = list(spec)  # type: ignore[arg-type]
        times = [float(k[0]) for k in knots]
        values = [_matrix(k[1], f"{name} (knot {i}, t = {k[0]!r})") for i, k in enumerate(knots)]
        return TimeMatrix(times, np.stack(values), name=name)
    if isinstance(spec, Sequence | np.ndarray) and not isinstance(spec, str | bytes):
        arr_ok = True
        try:
            np.asarray(spec, dtype=np.float64)
        except (TypeError, ValueError):
            arr_ok = False
        if not arr_ok:
            raise WeightsError.about(
                name,
                f"expected a number, 8 numbers (diagonal), 8x8 numbers, or a list of "
                f"[t, value] knots with increasing t, got {spec!r}",
            )
    return TimeMatrix.constant(spec, name=name)


@dataclass(frozen=True, init=False)
class Weights:
    r"""The weights of Eq. (6), and of the two members of the DQ-LQR family beside it.

    Parameters
    ----------
    s
        Terminal weight ``S >= 0``, constant (a number, 8 numbers or 8x8).
    q
        Error weight ``Q(t) >= 0``: any spec of :func:`as_weight`.
    r
        Effort weight ``R(t) > 0``: any spec of :func:`as_weight`.
    rate
        The rate weight ``W(t) > 0`` of the rate-penalised law (any spec of :func:`as_weight`),
        or None (the paper's law). With it the command is a state, ``z = [e; u]``, its rate
        ``w = du/dt`` the input, and the cost
        ``1/2 z(t_f)^T S_z z(t_f) + 1/2 int (e^T Q e + u^T R u + w^T W w) dt`` with
        ``S_z = diag(S, 0)`` (the terminal command is free).
    feedforward
        The feed-forward law: ``R`` weighs the command's deviation ``u + c`` from the reference's
        own motion (``c`` of Eq. (5), with a modelled disturbance's ``dc``) instead of ``u``.

    Raises
    ------
    WeightsError
        Naming ``"s"``, ``"q"``, ``"r"``, ``"rate"`` or ``"feedforward"`` and what was expected.
    """

    s: TimeMatrix
    q: TimeMatrix
    r: TimeMatrix
    rate: TimeMatrix | None
    feedforward: bool

    def __init__(
        self,
        s: WeightSpec = 0.0,
        q: WeightSpec = 1.0,
        r: WeightSpec = 0.001,
        rate: WeightSpec | None = None,
        feedforward: bool = False,
    ) -> None:
        s_ = as_weight(s, "s")
        if not s_.is_constant:
            raise WeightsError.about(
                "s",
                "the terminal weight S must be constant (a number, 8 numbers or 8x8), "
                "got time knots",
            )
        q_ = as_weight(q, "q")
        r_ = as_weight(r, "r")
        r_.require_positive_definite("r")
        w_ = None
        if rate is not None:
            w_ = as_weight(rate, "rate")
            w_.require_positive_definite("rate")
        if not isinstance(feedforward, bool | np.bool_):
            raise WeightsError.about("feedforward", f"expected true or false, got {feedforward!r}")
        object.__setattr__(self, "s", s_)
        object.__setattr__(self, "q", q_)
        object.__setattr__(self, "r", r_)
        object.__setattr__(self, "rate", w_)
        object.__setattr__(self, "feedforward", bool(feedforward))

    @classmethod
    def paper(cls, r: WeightSpec = 0.001) -> Weights:
        """The weights of Section IV: ``S = 0``, ``R = r I8``, and ``Q = q(t) I8`` with

        ``q = 0.001`` for ``t <= 0.5``, linear to ``1`` at ``t = 1``, ``1`` after
        (knots ``[[0, 0.001], [0.5, 0.001], [1, 1]]``, as in the paper scenario file).
        """
        from dqlqr.section4 import Q_KNOTS

        return cls(s=0.0, q=[list(k) for k in Q_KNOTS], r=r)

    @property
    def S(self) -> Array:
        """The terminal weight ``S`` (8, 8)."""
        return self.s.values[0].copy()

    @property
    def dim(self) -> int:
        """The planner's state dimension: 8 (``e``), or 16 (``[e; u]``) with a rate weight."""
        return 8 if self.rate is None else 16

    def replace(self, **changes: Any) -> Weights:
        """These weights with some of ``s``, ``q``, ``r``, ``rate``, ``feedforward`` changed."""
        fields = {
            "s": self.s,
            "q": self.q,
            "r": self.r,
            "rate": self.rate,
            "feedforward": self.feedforward,
        }
        unknown = set(changes) - set(fields)
        if unknown:
            raise InputError(f"Weights.replace: unknown fields {sorted(unknown)}")
        return Weights(**{**fields, **changes})

    def describe(self) -> dict[str, Any]:
        """``{"s": spec, "q": spec, "r": spec}`` (plus ``"rate"`` and ``"feedforward"`` when
        set), JSON-able; ``Weights(**d)`` rebuilds it."""
        out: dict[str, Any] = {
            "s": self.s.describe(),
            "q": self.q.describe(),
            "r": self.r.describe(),
        }
        if self.rate is not None:
            out["rate"] = self.rate.describe()
        if self.feedforward:
            out["feedforward"] = True
        return out
