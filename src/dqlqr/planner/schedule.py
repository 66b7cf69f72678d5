"""The schedule: ``P_k``, ``xi_k`` and ``R_k^-1`` on the grid, what a controller plays back.

A schedule is computed once (:func:`dqlqr.planner.plan`) before the robot moves, saved to and
loaded from ``.npz`` files, and checked against the reference and weights it is used with.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError, ScheduleError
from dqlqr.files import atomic_write, read_npz
from dqlqr.grid import CHUNK, chunks, times
from dqlqr.planner.dynamics import ModelledDisturbance
from dqlqr.trajectory import Trajectory
from dqlqr.weights import TimeMatrix, Weights

Array = NDArray[np.float64]


#: The version of the schedule file layout written by :meth:`Schedule.save`.
FORMAT_VERSION = 1


#: Decimals kept before hashing samples, so that last-bit noise does not change a hash.
HASH_DECIMALS = 12


_ARRAYS = ("t", "P", "xi", "Rinv", "meta")


IU = np.triu_indices(8)


IU0, IU1 = IU


# PACK[i, j] is the index of P[i, j] in the 36 packed upper-triangle entries
PACK = np.zeros((8, 8), dtype=np.intp)
PACK[IU] = np.arange(36)
PACK[IU[1], IU[0]] = np.arange(36)


#: The state dimensions a schedule has: 8 (the paper's ``e``) and 16 (the rate law's ``[e; u]``).
DIMS = (8, 16)


def packing(d: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """``(IU0, IU1, PACK)`` of a ``d x d`` symmetric matrix: its upper triangle's rows and
    columns (``numpy.triu_indices(d)`` order) and the packed index of each entry."""
    if d == 8:
        return IU0, IU1, PACK
    i0, i1 = np.triu_indices(d)
    pack = np.zeros((d, d), dtype=np.intp)
    pack[i0, i1] = np.arange(i0.size)
    pack[i1, i0] = np.arange(i0.size)
    return i0, i1, pack


def sample_hash(*arrays: Array) -> str:
    h = hashlib.sha256()
    for a in arrays:
        _hash_update(h, a)
    return h.hexdigest()


def _hash_update(h: Any, a: ArrayLike) -> None:
    h.update(_rounded_bytes(a))


def _rounded_bytes(a: ArrayLike) -> bytes:
    """The bytes hashed for ``a``: rounded to :data:`HASH_DECIMALS`, little-endian float64."""
    r = np.round(np.asarray(a, dtype=np.float64), HASH_DECIMALS) + 0.0  # + 0.0: no -0.0
    return np.ascontiguousarray(r, dtype="<f8").tobytes()


def reference_hash(trajectory: Trajectory, t: ArrayLike) -> str:
    """sha256 of the samples ``h_d(t_k)`` and ``dh_d/dt(t_k)``, rounded to 12 decimals."""
    h_d, dh_d = trajectory.sample(t)
    return sample_hash(h_d, dh_d)


def weights_hash(weights: Weights, t: ArrayLike) -> str:
    """sha256 of ``S``, ``Q(t_k)`` and ``R(t_k)`` on the grid, rounded to 12 decimals.

    Hashed a chunk of the grid at a time (the digest of the whole arrays, in less memory).
    """
    return weights_hashes([weights], t)[0]


def weights_hashes(weights: Sequence[Weights], t: ArrayLike) -> list[str]:
    """:func:`weights_hash` of each of ``weights``, the work shared where it can be.

    The digest reads ``S``, then ``Q(t_k)``, then ``R(t_k)``: weights with equal ``S`` and
    ``Q`` (a sweep over ``r``) share the state after ``Q``. A weight with a single knot is the
    same rounded matrix at every ``t_k``, so its samples are that matrix's bytes repeated.
    """
    t = np.asarray(t, dtype=np.float64)
    after_q: list[tuple[Weights, Any]] = []
    out = []
    for w in weights:
        state = next((h for v, h in after_q if v.s == w.s and v.q == w.q), None)
        if state is None:
            state = hashlib.sha256()
            _hash_update(state, w.S)
            _hash_samples(state, w.q, t)
            after_q.append((w, state))
        h = state.copy()
        _hash_samples(h, w.r, t)
        if w.rate is not None:  # the family's members (the paper's weights: the digest as before)
            h.update(b"rate")
            _hash_samples(h, w.rate, t)
        if w.feedforward:
            h.update(b"feedforward")
        out.append(h.hexdigest())
    return out


def _hash_samples(h: Any, weight: TimeMatrix, t: Array) -> None:
    """Feed ``h`` the samples ``weight(t_k)``, rounded as :func:`_hash_update` does."""
    if weight.times.size == 1:
        one = _rounded_bytes(weight.values[0])
        for sl in chunks(t.size):
            h.update(one * (sl.stop - sl.start))
        return
    for sl in chunks(t.size):
        _hash_update(h, weight.at(t[sl]))


def disturbance_hash(
    disturbance: ModelledDisturbance | None, trajectory: Trajectory, t: Array
) -> str | None:
    """sha256 of the disturbance terms ``dA, dc`` on the grid (None without a disturbance)."""
    if disturbance is None:
        return None
    h_d, _ = trajectory.sample(t)
    h = hashlib.sha256()
    for part in (0, 1):
        for sl in chunks(t.size):
            _hash_update(h, disturbance.error_terms(t[sl], h_d[sl])[part])
    return h.hexdigest()


def describe_object(obj: object) -> Any:
    describe = getattr(obj, "describe", None)
    if callable(describe):
        return describe()
    return None if obj is None else {"kind": type(obj).__name__}


class Schedule:
    r"""The solution of Eq. (13) on the grid ``t_k = k \tau``, ready for the controller.

    Each parameter is also the attribute of the same name.

    Parameters
    ----------
    t
        Grid times ``(N + 1,)``, ``t_k = k * step``.
    P
        Riccati solution ``P(t_k)`` ``(N + 1, 8, 8)``, symmetric.
    xi
        Feed-forward term ``xi(t_k)`` ``(N + 1, 8)``.
    Rinv
        ``R(t_k)^{-1}`` ``(N + 1, 8, 8)``.
    meta
        JSON-able metadata: ``format_version``, ``trajectory``, ``weights``, ``disturbance``,
        ``solver``, ``step``, ``horizon``, ``n_steps``, ``reference_hash``, ``weights_hash``,
        ``disturbance_hash``.

    The arrays are read-only. The optimal command of Eqs. (8) and (10) is
    ``u_k = -R_k^{-1} (P_k e + xi_k)`` (:meth:`command`).

    **Storage.** ``P`` is kept as its 36 upper-triangle entries per step (:attr:`P_upper`) and
    a constant ``R^{-1}`` once, so a ten-minute plan at 1 kHz takes 0.2 GB, not 1.2 GB;
    :attr:`P`, :attr:`Rinv` and :attr:`gain` build the full ``(N + 1, 8, 8)`` arrays when
    asked for, and :meth:`command` computes the gains ``R_k^{-1} P_k`` a chunk of
    :data:`CHUNK` steps at a time. (A given ``P`` loses its lower triangle, which the checks
    hold equal to the upper one within 1e-9.)
    """

    def __init__(
        self,
        t: ArrayLike,
        P: ArrayLike,
        xi: ArrayLike,
        Rinv: ArrayLike,
        meta: dict[str, Any] | None = None,
        offset: ArrayLike | None = None,
    ) -> None:
        t_, P_, xi_, R_ = _validated(t, P, xi, Rinv, "schedule")
        off = None if offset is None else _validated_offset(offset, t_.size, "schedule")
        rinv_const = R_[0] if np.all(R_ == R_[0]) else None
        i0, i1, _ = packing(P_.shape[1])
        self._setup(
            t_,
            P_[:, i0, i1],
            xi_,
            rinv_const,
            None if rinv_const is not None else R_[:, IU0, IU1],
            {} if meta is None else meta,
            off,
        )

    @classmethod
    def from_upper(
        cls,
        t: Array,
        P_upper: Array,
        xi: Array,
        rinv_const: Array | None,
        rinv_upper: Array | None,
        meta: dict[str, Any],
        offset: Array | None = None,
    ) -> Schedule:
        """A schedule from the planner's packed arrays (checked there)."""
        self = cls.__new__(cls)
        self._setup(t, P_upper, xi, rinv_const, rinv_upper, meta, offset)
        return self

    def _setup(
        self,
        t: Array,
        P_upper: Array,
        xi: Array,
        rinv_const: Array | None,
        rinv_upper: Array | None,
        meta: dict[str, Any],
        offset: Array | None = None,
    ) -> None:
        self.t = np.ascontiguousarray(t, dtype=np.float64)
        #: The state dimension: 8 (``e``), or 16 (``[e; u]``, the rate law's).
        self.dim = int(xi.shape[1])
        self._iu0, self._iu1, self._pack = packing(self.dim)
        #: The feed-forward law's ``c_k`` (N + 1, 8) (``-u = R^-1 P e + c``), else None.
        self.offset = None if offset is None else np.ascontiguousarray(offset, dtype=np.float64)
        self._P_upper = np.ascontiguousarray(P_upper, dtype=np.float64)
        self.xi = np.ascontiguousarray(xi, dtype=np.float64)
        self._rinv_const = None if rinv_const is None else np.array(rinv_const, dtype=np.float64)
        # R^-1 = rho I (the paper's weights): R^-1 P is rho P, bit for bit, without a product
        self._rinv_scalar: float | None = None
        if self._rinv_const is not None:
            rho = float(self._rinv_const[0, 0])
            if np.array_equal(self._rinv_const, rho * np.eye(8)) and np.isfinite(rho):
                self._rinv_scalar = rho
        self._rinv_upper = rinv_upper
        self.meta = meta
        # k_k = R_k^-1 xi_k, so that a command is one matvec and one add (rho xi: the same bits);
        # the rate law's: W_k^-1 xi_u,k (the command's rows of xi)
        xi_u = self.xi if self.dim == 8 else self.xi[:, 8:]
        if self._rinv_scalar is not None:
            self._ff = self._rinv_scalar * xi_u
        else:
            self._ff = np.empty_like(xi_u)
            for sl in chunks(self.t.size):
                self._ff[sl] = (self._rinv(sl) @ xi_u[sl, :, None])[..., 0]
        if self.offset is not None:  # the feed-forward law: -u = R^-1 P e + c
            self._ff = self._ff + self.offset
        for a in (
            self.t, self._P_upper, self.xi, self._ff, self._rinv_const, self._rinv_upper,
            self.offset,
        ):  # fmt: skip
            if a is not None:
                a.setflags(write=False)
        self._block = -1
        self._block_minus_gain = np.empty((0, 8, 8))
        self._block_rate: tuple[Array, Array, Array] = (
            np.empty((0, 8, 8)), np.empty((0, 8, 8)), np.empty((0, 8)),
        )  # fmt: skip

    def __repr__(self) -> str:
        return (
            f"Schedule({self.n_steps} steps of {self.step:g} s, solver "
            f"{self.meta.get('solver')!r}, weights {self.meta.get('weights')})"
        )

    def _rinv(self, sl: slice | NDArray[Any]) -> Array:
        """``R_k^{-1}`` for the grid indices ``sl``: ``(8, 8)`` when constant, else stacked."""
        if self._rinv_const is not None:
            return self._rinv_const
        assert self._rinv_upper is not None
        return self._rinv_upper[sl][:, PACK]

    @property
    def P(self) -> Array:
        """``P(t_k)`` ``(N + 1, d, d)``, built from :attr:`P_upper` (read-only)."""
        out = self._P_upper[:, self._pack]
        out.setflags(write=False)
        return out

    @property
    def P_upper(self) -> Array:
        """The upper triangle of ``P(t_k)``, ``(N + 1, d (d + 1) / 2)`` in
        ``numpy.triu_indices(d)`` order (``d = 8``: 36 entries)."""
        return self._P_upper

    @property
    def rate(self) -> bool:
        """Whether this is the rate-penalised law's schedule (state ``[e; u]``, ``dim`` 16:
        ``P`` 16x16): then :attr:`Rinv` holds ``W^-1`` and :meth:`rate_law` gives the law."""
        return self.dim == 16

    @property
    def Rinv(self) -> Array:
        """``R(t_k)^{-1}`` ``(N + 1, 8, 8)`` (read-only; a broadcast view when constant)."""
        if self._rinv_const is not None:
            return np.broadcast_to(self._rinv_const, (self.t.size, 8, 8))
        out = self._rinv(slice(None))
        out.setflags(write=False)
        return out

    @property
    def Rinv_constant(self) -> Array | None:
        """``R^{-1}`` (8, 8) when it is the same at every step, else ``None``."""
        return self._rinv_const

    @property
    def step(self) -> float:
        """The grid step ``tau`` in seconds."""
        return float(self.t[1] - self.t[0])

    @property
    def horizon(self) -> float:
        """The final time ``t_f = t_N`` in seconds."""
        return float(self.t[-1])

    @property
    def n_steps(self) -> int:
        """``N``: the grid has ``N + 1`` points."""
        return int(self.t.size - 1)

    @property
    def gain(self) -> Array:
        """The feedback gains ``R_k^{-1} P_k``, ``(N + 1, 8, 8)`` (read-only, built on demand)."""
        out = np.empty((self.t.size, 8, 8))
        for sl in chunks(self.t.size):
            out[sl] = self.gains(sl)
        out.setflags(write=False)
        return out

    @property
    def feedforward(self) -> Array:
        """The feed-forward terms ``R_k^{-1} xi_k``, ``(N + 1, 8)`` (read-only)."""
        return self._ff

    def gains(self, steps: slice | NDArray[Any]) -> Array:
        """The feedback gains ``R_k^{-1} P_k`` (c, 8, 8) of the grid steps ``steps``; for the rate
        law ``W_k^{-1} [P_ue P_uu]`` (c, 8, 16): ``w_k = -(gains [e; u] + feedforward)``."""
        if self.dim != 8:
            P = self._P_upper[steps][:, self._pack[8:]]
            if self._rinv_scalar is not None:
                P *= self._rinv_scalar
                return P
            return self._rinv(steps) @ P
        P = self._P_upper[steps][:, PACK]
        if self._rinv_scalar is not None:
            P *= self._rinv_scalar
            return P
        return self._rinv(steps) @ P

    def rate_law(self, steps: slice | NDArray[Any], step: float) -> tuple[Array, Array, Array]:
        r"""The rate law on the grid steps ``steps`` as ``(G, U, f)``, (c, 8, 8) twice and (c, 8):
        ``-u_k = G_k e_k + U_k u_{k-1} + f_k``, from

        .. math::

            u_k = u_{k-1} + \tau w_k, \qquad
            w_k = -W_k^{-1} [0\; I] (P_k [e_k; u_{k-1}] + \xi_k),

        so ``G = tau W^-1 P_ue``, ``U = tau W^-1 P_uu - I`` and ``f = tau W^-1 xi_u``
        (``tau`` = ``step``, the loop's).
        """
        if self.dim != 16:
            raise ScheduleError("rate_law: this schedule is not the rate-penalised law's")
        K = self.gains(steps)
        K *= step
        G = K[:, :, :8]
        U = K[:, :, 8:]
        U -= np.eye(8)
        return G, U, step * self._ff[steps]

    def index(self, t: float) -> int:
        """The grid index ``k`` nearest to time ``t``; InputError outside ``[0, t_f]``."""
        k = round(float(t) / self.step) if np.isfinite(t) else -1
        if not 0 <= k <= self.n_steps:
            raise InputError(f"t: {t!r} s is outside the schedule's grid [0, {self.horizon:g}] s")
        return k

    def command(self, k: int, e: ArrayLike, u_prev: ArrayLike | None = None) -> Array:
        r"""The optimal task-space command at grid index ``k``, Eqs. (8) and (10).

        .. math:: u_k = -R_k^{-1} (P_k e + \xi_k)

        Parameters
        ----------
        k
            Grid index, ``0 <= k <= N`` (negative counts from the end, as in numpy).
        e
            The error ``vec(1 - h* h_d)`` (8,).

        u_prev
            The rate law's previous command ``u_{k-1}`` (8,) (zero if None; an array of
            float64, not checked: a real-time loop's call); the law is then
            :meth:`rate_law` at the schedule's step.

        Returns
        -------
        u
            (8,); computed as ``-(K_k e + k_k)`` with ``K_k = R_k^{-1} P_k`` (computed for
            :data:`CHUNK` steps at a time) and ``k_k = R_k^{-1} xi_k`` (equal up to rounding).
        """
        size = self.t.size
        if k < 0:
            k += size
        if not 0 <= k < size:
            raise IndexError(f"k: index {k} is out of the grid 0..{size - 1}")
        block, i = divmod(k, CHUNK)
        if self.dim != 8:
            if block != self._block:
                # u = (-G) e + (-U) u_prev - f, the chunk's three at once
                G, U, f = self.rate_law(slice(block * CHUNK, (block + 1) * CHUNK), self.step)
                self._block_rate = (np.negative(G), np.negative(U), f)
                self._block = block
            mG, mU, f = self._block_rate
            ur: Array = mG[i].dot(e)
            if u_prev is not None:
                ur += mU[i].dot(u_prev)
            ur -= f[i]
            return ur
        if block != self._block:
            # -K_k: u = (-K_k) e - k_k has the bits of -(K_k e + k_k), in one call less
            self._block_minus_gain = np.negative(
                self.gains(slice(block * CHUNK, (block + 1) * CHUNK))
            )
            self._block = block
        u = self._block_minus_gain[i].dot(e)
        u -= self._ff[k]
        return u

    def commands(self, e: ArrayLike, k: ArrayLike | None = None) -> Array:
        r"""Batched :meth:`command`: ``u_k = -R_k^{-1} (P_k e_k + \xi_k)``.

        Parameters
        ----------
        e
            Errors ``(M, 8)``.
        k
            Grid indices ``(M,)``; default ``0..N`` (then ``M = N + 1``).
        """
        if self.dim != 8:
            raise ScheduleError("commands: the rate law's command depends on the previous one")
        idx = np.arange(self.t.size) if k is None else np.asarray(k, dtype=np.intp)
        ee = np.asarray(e, dtype=np.float64)
        if ee.shape != idx.shape + (8,):
            raise InputError(f"e: expected shape {idx.shape + (8,)}, got {ee.shape}")
        return -((self.gains(idx) @ ee[..., None])[..., 0] + self._ff[idx])

    # ------------------------------------------------------------------------ files

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the schedule to ``path`` as ``.npz``, atomically.

        The arrays ``t``, ``P``, ``xi``, ``Rinv`` and ``meta`` (a JSON string) go to a temporary
        file in the same folder, which then replaces ``path`` (:func:`os.replace`), so a
        reader never sees a half-written file.

        Raises
        ------
        InputError
            If the folder does not exist.
        """
        meta = json.dumps(self.meta, sort_keys=True)
        arrays: dict[str, Any] = {"t": self.t, "P": self.P, "xi": self.xi, "Rinv": self.Rinv}
        arrays["meta"] = np.array(meta)  # the order of the files in the archive, as before
        if self.offset is not None:
            arrays["offset"] = self.offset
        return atomic_write(path, lambda f: np.savez(f, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Schedule:
        """Read a schedule written by :meth:`save`, checking it thoroughly.

        Raises
        ------
        ScheduleError
            Naming the file, if it is missing or unreadable, not a valid ``.npz``
            (corrupted, truncated), lacks an array, has inconsistent shapes, non-finite values,
            an asymmetric ``P``, an invalid grid, or ``meta`` that is not JSON of format
            version 1.
        """
        path = Path(path)
        name = f"schedule file {str(path)!r}"
        arrays = read_npz(
            path,
            label=name,
            kind="schedule",
            required=_ARRAYS,
            error=ScheduleError,
            hint="; write it with `dqlqr plan`",
        )
        meta_arr = arrays.pop("meta")
        if meta_arr.shape != () or meta_arr.dtype.kind != "U":
            raise ScheduleError(f"{name}: 'meta' must be a JSON string")
        try:
            meta = json.loads(str(meta_arr))
        except json.JSONDecodeError as exc:
            raise ScheduleError(f"{name}: 'meta' is not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ScheduleError(f"{name}: 'meta' must be a JSON object")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ScheduleError(
                f"{name}: format_version is {meta.get('format_version')!r}, this dqlqr reads "
                f"version {FORMAT_VERSION}; plan it again"
            )
        for k in ("step", "horizon", "solver", "reference_hash", "weights_hash"):
            if k not in meta:
                raise ScheduleError(f"{name}: 'meta' lacks the key {k!r}")
        t, P, xi, Rinv = _validated(arrays["t"], arrays["P"], arrays["xi"], arrays["Rinv"], name)
        for k, have in (("step", float(t[1] - t[0])), ("horizon", float(t[-1]))):
            want = meta[k]
            if not isinstance(want, int | float) or abs(have - want) > 1e-9 * max(1.0, abs(want)):
                raise ScheduleError(f"{name}: meta {k} = {want!r} but the grid has {have!r}")
        offset = arrays.get("offset")
        wmeta: dict[str, Any] = meta["weights"] if isinstance(meta.get("weights"), dict) else {}
        ff, rate = bool(wmeta.get("feedforward", False)), "rate" in wmeta
        if (P.shape[1] == 16) != rate:
            raise ScheduleError(
                f"{name}: 'P' is {P.shape[1]}x{P.shape[1]} but the weights in 'meta' "
                f"{'have a' if rate else 'have no'} rate weight (16x16 goes with one)"
            )
        if (offset is not None) != (ff and not rate):
            has = "has" if offset is not None else "lacks"
            raise ScheduleError(
                f"{name}: the feed-forward law's schedule (feedforward, no rate) has an 'offset' "
                f"array and any other none; this one {has} it"
            )
        return cls(t=t, P=P, xi=xi, Rinv=Rinv, meta=meta, offset=offset)

    def check_matches(
        self,
        trajectory: Trajectory,
        weights: Weights,
        step: float,
        horizon: float,
        disturbance: ModelledDisturbance | None = None,
    ) -> None:
        """Raise :class:`ScheduleError` unless this schedule was planned for these inputs.

        A schedule depends on the grid, the reference samples ``h_d(t_k), dh_d(t_k)`` and the
        weights ``S, Q(t_k), R(t_k)`` (and a modelled disturbance), never on the robot or its
        start. The reference counts up to one sign: ``-h_d, -dh_d`` give the same
        ``h_d* dh_d``, so the same ``A``, ``c`` (Eq. (5)) and the same ``P``, ``xi``; a start a
        full joint turn away puts a sampled reference on that other sign. Checks, in order:
        step, horizon, reference, weights, disturbance; the message says which differs and how.
        """
        tol = 1e-9 * max(1.0, abs(horizon))
        if abs(self.step - step) > 1e-9 * abs(step):
            raise ScheduleError(
                f"step differs: the schedule has {self.step:g} s, asked for {step:g} s"
            )
        if abs(self.horizon - horizon) > tol:
            raise ScheduleError(
                f"horizon differs: the schedule has {self.horizon:g} s, asked for {horizon:g} s"
            )
        t = self.t
        if np.abs(times(self.n_steps, step) - t).max() > tol:
            raise ScheduleError("grid differs: the schedule's times are not k * step")
        h_d, dh_d = trajectory.sample(t)
        want = self.meta.get("reference_hash")
        if sample_hash(h_d, dh_d) != want and sample_hash(-h_d, -dh_d) != want:
            what = _differences(self.meta.get("trajectory"), describe_object(trajectory), "samples")
            raise ScheduleError(
                "reference differs: a schedule depends only on the reference samples "
                "h_d(t_k), dh_d(t_k) (up to one sign) and the weights, and these samples are "
                f"not the ones it was planned for; {what}"
            )
        if weights_hash(weights, t) != self.meta.get("weights_hash"):
            raise ScheduleError(
                "weights differ: the schedule was planned with other weights S, Q(t), R(t); "
                f"{_differences(self.meta.get('weights'), weights.describe(), 'weights')}"
            )
        if disturbance_hash(disturbance, trajectory, t) != self.meta.get("disturbance_hash"):
            what = _differences(self.meta.get("disturbance"), describe_object(disturbance), "terms")
            raise ScheduleError(
                "disturbance differs: the schedule was planned with another modelled "
                f"disturbance; {what}"
            )


def _differences(planned: Any, given: Any, what: str) -> str:
    """``"amplitude: schedule 0.1, given 0.2"``, for the keys of two descriptions that differ."""
    if isinstance(planned, dict) and isinstance(given, dict):
        keys = list(dict.fromkeys([*planned, *given]))
        diff = [
            f"{k}: schedule {planned.get(k)!r}, given {given.get(k)!r}"
            for k in keys
            if planned.get(k) != given.get(k)
        ]
        if diff:
            return "; ".join(diff)
        return (
            f"the descriptions are equal ({given}), so the {what} themselves changed "
            "(a file edited since planning?)"
        )
    if planned == given:
        return f"both are described as {given!r}, so the {what} themselves changed"
    return f"schedule: {planned!r}, given: {given!r}"


def _validated(t: Any, P: Any, xi: Any, Rinv: Any, name: str) -> tuple[Array, Array, Array, Array]:
    """Shape, dtype, finiteness, grid and symmetry checks shared by the constructor and load."""
    out = []
    for k, a in (("t", t), ("P", P), ("xi", xi), ("Rinv", Rinv)):
        arr = np.asarray(a)
        if arr.dtype.kind not in "fiu":
            raise ScheduleError(f"{name}: {k!r} must hold real numbers, got dtype {arr.dtype}")
        out.append(np.array(arr, dtype=np.float64))
    t_, P_, xi_, R_ = out
    if t_.ndim != 1 or t_.size < 2:
        raise ScheduleError(f"{name}: 't' must have shape (N + 1,) with N >= 1, got {t_.shape}")
    n = t_.size
    d = P_.shape[1] if P_.ndim == 3 and P_.shape[1] in DIMS else 8
    for k, a, want in (("P", P_, (n, d, d)), ("xi", xi_, (n, d)), ("Rinv", R_, (n, 8, 8))):
        if a.shape != want:
            raise ScheduleError(
                f"{name}: {k!r} must have shape {want} for {n} times, got {a.shape}"
            )
    for k, a in (("t", t_), ("P", P_), ("xi", xi_), ("Rinv", R_)):
        if not np.all(np.isfinite(a)):
            bad = int(np.argwhere(~np.isfinite(a))[0][0])
            raise ScheduleError(f"{name}: {k!r} has NaN or inf (first at index {bad})")
    step = t_[1] - t_[0]
    if t_[0] != 0.0 or not step > 0:
        raise ScheduleError(f"{name}: 't' must start at 0 and increase, got {t_[:2].tolist()}")
    if np.abs(t_ - np.arange(n) * step).max() > 1e-9 * max(1.0, float(t_[-1])):
        raise ScheduleError(f"{name}: 't' is not the uniform grid k * step")
    for k, a in (("P", P_), ("Rinv", R_)):
        asym = np.abs(a - np.swapaxes(a, -1, -2)).max(axis=(1, 2))
        scale = np.abs(a).max(axis=(1, 2))
        bad_k = np.flatnonzero(asym > 1e-9 * scale)
        if bad_k.size:
            i = int(bad_k[0])
            raise ScheduleError(
                f"{name}: {k!r} is not symmetric at t = {t_[i]:g} s "
                f"(|M - M^T| = {asym[i]:.3g}, |M| = {scale[i]:.3g})"
            )
    return t_, P_, xi_, R_


def _validated_offset(offset: Any, n: int, name: str) -> Array:
    """The feed-forward law's ``c_k`` (n, 8): real, finite."""
    a = np.asarray(offset)
    if a.dtype.kind not in "fiu" or a.shape != (n, 8):
        raise ScheduleError(
            f"{name}: 'offset' must hold real numbers of shape {(n, 8)}, got {a.dtype} {a.shape}"
        )
    a = np.array(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ScheduleError(f"{name}: 'offset' has NaN or inf")
    return a
