r"""Dual quaternion algebra on plain ``(..., 8)`` arrays.

Conventions (the paper's and DQ Robotics'): a dual quaternion :math:`\underline{h} = P +
\varepsilon D` is stored as ``vec h = [w, x, y, z, w', x', y', z']``, primary part then dual
part, scalar first. A rigid pose with rotation quaternion ``r`` and translation ``t`` is the
unit dual quaternion :math:`\underline{h} = r + \varepsilon \tfrac12 t r`.

Every function is batched over leading axes: a whole trajectory of poses is one call. Inputs
are converted with :func:`numpy.asarray` and must end in the axis size stated.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError

if TYPE_CHECKING:
    import pinocchio as pin

Array = NDArray[np.float64]

#: ``C8 = diag(1, -1, -1, -1, 1, -1, -1, -1)``, so that ``vec h* = C8 vec h``.
C8: Array = np.diag([1.0, -1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0])
C8.setflags(write=False)

#: The unit dual quaternion ``1``.
ONE: Array = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
ONE.setflags(write=False)

_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


def _as(a: ArrayLike, size: int, name: str) -> Array:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise InputError(f"{name}: expected an array of shape (..., {size}), got shape {arr.shape}")
    return arr


# ---------------------------------------------------------------------------- quaternions


def qmul(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product of quaternions ``(..., 4)`` (scalar first)."""
    a = _as(a, 4, "a")
    b = _as(b, 4, "b")
    a0, a1, a2, a3 = np.moveaxis(a, -1, 0)
    b0, b1, b2, b3 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ],
        axis=-1,
    )


def qconj(q: ArrayLike) -> Array:
    """Quaternion conjugate ``q* = q0 - q1 i - q2 j - q3 k``."""
    return _as(q, 4, "q") * _CONJ


def hplus4(q: ArrayLike) -> Array:
    """Left Hamilton operator of a quaternion, ``vec(q p) = H4+(q) vec p``, ``(..., 4, 4)``."""
    q = _as(q, 4, "q")
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    rows = [
        [q0, -q1, -q2, -q3],
        [q1, q0, -q3, q2],
        [q2, q3, q0, -q1],
        [q3, -q2, q1, q0],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def hminus4(q: ArrayLike) -> Array:
    """Right Hamilton operator of a quaternion, ``vec(p q) = H4-(q) vec p``, ``(..., 4, 4)``."""
    q = _as(q, 4, "q")
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    rows = [
        [q0, -q1, -q2, -q3],
        [q1, q0, q3, -q2],
        [q2, -q3, q0, q1],
        [q3, q2, -q1, q0],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def quat_from_matrix(R: ArrayLike) -> Array:
    """Unit quaternion ``(..., 4)`` of rotation matrices ``(..., 3, 3)``, with ``w >= 0``.

    Shepperd's method: the largest of ``w, x, y, z`` is taken from the diagonal and the others
    from the off-diagonal sums, which is accurate for every rotation.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise InputError(f"R: expected rotation matrices of shape (..., 3, 3), got {R.shape}")
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    cand = np.stack([trace, m00, m11, m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    # s = 4 |q_k|, from 4 q_k^2 = 1 + 2 cand_k - trace
    s = 2.0 * np.sqrt(1.0 + 2.0 * np.take_along_axis(cand, k[..., None], -1)[..., 0] - trace)
    r21m12 = R[..., 2, 1] - R[..., 1, 2]
    r02m20 = R[..., 0, 2] - R[..., 2, 0]
    r10m01 = R[..., 1, 0] - R[..., 0, 1]
    r10p01 = R[..., 1, 0] + R[..., 0, 1]
    r02p20 = R[..., 0, 2] + R[..., 2, 0]
    r21p12 = R[..., 2, 1] + R[..., 1, 2]
    options = [
        np.stack([s / 4, r21m12 / s, r02m20 / s, r10m01 / s], -1),
        np.stack([r21m12 / s, s / 4, r10p01 / s, r02p20 / s], -1),
        np.stack([r02m20 / s, r10p01 / s, s / 4, r21p12 / s], -1),
        np.stack([r10m01 / s, r02p20 / s, r21p12 / s, s / 4], -1),
    ]
    q = np.choose(k[..., None], options)
    q = q * np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def matrix_from_quat(q: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` (scalar first)."""
    q = _as(q, 4, "q")
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


# ---------------------------------------------------------------------- dual quaternions


def primary(h: ArrayLike) -> Array:
    """Primary part ``P`` (..., 4) of ``h = P + eps D``."""
    return _as(h, 8, "h")[..., :4]


def dual(h: ArrayLike) -> Array:
    """Dual part ``D`` (..., 4) of ``h = P + eps D``."""
    return _as(h, 8, "h")[..., 4:]


def mul(a: ArrayLike, b: ArrayLike) -> Array:
    r"""Dual quaternion product ``a b = Pa Pb + eps (Pa Db + Da Pb)``."""
    a = _as(a, 8, "a")
    b = _as(b, 8, "b")
    pa, da = a[..., :4], a[..., 4:]
    pb, db = b[..., :4], b[..., 4:]
    return np.concatenate([qmul(pa, pb), qmul(pa, db) + qmul(da, pb)], axis=-1)


def conj(h: ArrayLike) -> Array:
    """Dual quaternion conjugate ``h* = P* + eps D*``, that is ``vec h* = C8 vec h``."""
    return _as(h, 8, "h") * np.diag(C8)


def hplus(h: ArrayLike) -> Array:
    """Left Hamilton operator ``H8+(h) = [[H4+(P), 0], [H4+(D), H4+(P)]]``, Eq. (1).

    ``vec(a b) = H8+(a) vec b``. Shape ``(..., 8, 8)``.
    """
    h = _as(h, 8, "h")
    return _blocks(hplus4(h[..., :4]), hplus4(h[..., 4:]))


def hminus(h: ArrayLike) -> Array:
    """Right Hamilton operator ``H8-(h) = [[H4-(P), 0], [H4-(D), H4-(P)]]``, Eq. (1).

    ``vec(a b) = H8-(b) vec a``. Shape ``(..., 8, 8)``.
    """
    h = _as(h, 8, "h")
    return _blocks(hminus4(h[..., :4]), hminus4(h[..., 4:]))


def _blocks(hp: Array, hd: Array) -> Array:
    out = np.zeros(hp.shape[:-2] + (8, 8))
    out[..., :4, :4] = hp
    out[..., 4:, 4:] = hp
    out[..., 4:, :4] = hd
    return out


def norm(h: ArrayLike) -> Array:
    r"""Dual number norm ``||h|| = sqrt(h h*) = |P| + eps (P . D) / |P|``, as ``(..., 2)``.

    A unit dual quaternion has norm ``[1, 0]``: ``|P| = 1`` and ``P . D = 0``.
    """
    h = _as(h, 8, "h")
    p = np.linalg.norm(h[..., :4], axis=-1)
    pd = np.sum(h[..., :4] * h[..., 4:], axis=-1)
    return np.stack([p, pd / p], axis=-1)


def normalize(h: ArrayLike) -> Array:
    r"""The unit dual quaternion ``h / ||h||``: ``P/|P| + eps (D/|P| - P (P.D)/|P|^3)``.

    Removes drift from both unit-norm constraints (``|P| = 1`` and ``P . D = 0``).
    """
    h = _as(h, 8, "h")
    p, d = h[..., :4], h[..., 4:]
    n = np.linalg.norm(p, axis=-1, keepdims=True)
    if np.any(n == 0.0):
        raise InputError("h: cannot normalise a dual quaternion with zero primary part")
    pd = np.sum(p * d, axis=-1, keepdims=True)
    return np.concatenate([p / n, d / n - p * pd / n**3], axis=-1)


def is_unit(h: ArrayLike, atol: float = 1e-9) -> bool:
    """Whether every ``h`` is a unit dual quaternion to ``atol``."""
    nrm = norm(h)
    return bool(np.all(np.abs(nrm[..., 0] - 1.0) <= atol) and np.all(np.abs(nrm[..., 1]) <= atol))


def from_pose(rotation: ArrayLike, translation: ArrayLike) -> Array:
    r"""Pose ``h = r + eps (1/2) t r`` from a unit quaternion ``r`` (..., 4) and ``t`` (..., 3)."""
    r = _as(rotation, 4, "rotation")
    t = _as(translation, 3, "translation")
    tq = np.concatenate([np.zeros(t.shape[:-1] + (1,)), t], axis=-1)
    r, tq = np.broadcast_arrays(r, tq)
    return np.concatenate([r, 0.5 * qmul(tq, r)], axis=-1)


def rotation(h: ArrayLike) -> Array:
    """The rotation quaternion ``r = P`` (..., 4) of a pose (its sign is kept as stored)."""
    return primary(h).copy()


def translation(h: ArrayLike) -> Array:
    """The translation ``t = 2 D r*`` (..., 3) of a pose."""
    h = _as(h, 8, "h")
    return 2.0 * qmul(h[..., 4:], qconj(h[..., :4]))[..., 1:]


def from_matrix(T: ArrayLike) -> Array:
    """Pose from homogeneous matrices ``(..., 4, 4)``; the rotation quaternion has ``w >= 0``.

    A matrix does not fix the sign of ``h`` (``h`` and ``-h`` are the same pose): use
    :func:`align_sign` to make a sequence continuous.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"T: expected homogeneous matrices of shape (..., 4, 4), got {T.shape}")
    return from_pose(quat_from_matrix(T[..., :3, :3]), T[..., :3, 3])


def to_matrix(h: ArrayLike) -> Array:
    """Homogeneous matrices ``(..., 4, 4)`` of poses ``h``."""
    h = _as(h, 8, "h")
    out = np.zeros(h.shape[:-1] + (4, 4))
    out[..., :3, :3] = matrix_from_quat(h[..., :4])
    out[..., :3, 3] = translation(h)
    out[..., 3, 3] = 1.0
    return out


def from_se3(M: pin.SE3) -> Array:
    """Pose of a :class:`pinocchio.SE3` (rotation quaternion with ``w >= 0``)."""
    return from_matrix(np.asarray(M.homogeneous))


def to_se3(h: ArrayLike) -> pin.SE3:
    """The :class:`pinocchio.SE3` of a single pose ``h`` (8,)."""
    import pinocchio as pin

    T = to_matrix(h)
    if T.ndim != 2:
        raise InputError(f"h: to_se3 takes a single pose of shape (8,), got {np.shape(h)}")
    return pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())


def align_sign(h: ArrayLike, reference: ArrayLike | None = None) -> Array:
    """Flip signs so that consecutive poses of ``h`` (N, 8) are continuous (``h_k . h_{k-1} >= 0``).

    With ``reference`` (8,), the first pose is also put on the side of ``reference``.
    """
    h = np.array(_as(h, 8, "h"), copy=True)
    if h.ndim == 1:
        h = h[None]
        single = True
    else:
        single = False
    prim = h[..., :4]
    dots = np.sum(prim[1:] * prim[:-1], axis=-1)
    flips = np.concatenate([[1.0], np.where(dots < 0.0, -1.0, 1.0)])
    signs = np.cumprod(flips)
    if reference is not None:
        ref = _as(reference, 8, "reference")
        if float(np.dot(prim[0], ref[:4])) < 0.0:
            signs = -signs
    h *= signs[:, None]
    return h[0] if single else h


def log(h: ArrayLike) -> Array:
    r"""Logarithm of unit dual quaternions: ``log h = (phi/2) n + eps (1/2) t``.

    ``phi`` in ``[0, 2 pi]`` is the rotation angle of ``r = cos(phi/2) + n sin(phi/2)`` (so
    ``h`` and ``-h`` have different logarithms) and ``t`` the translation. The result is a pure
    dual quaternion (zero scalar parts).
    """
    h = _as(h, 8, "h")
    r = h[..., :4]
    v = r[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    half = np.arctan2(s, r[..., 0])  # phi / 2 in [0, pi]
    small = s < 1e-12
    # half / s -> 1 / w as s -> 0 with w > 0; r = -1 (a turn of 2 pi) has no axis: take x.
    scale = np.where(small, 1.0, half / np.where(small, 1.0, s))
    out = np.zeros(h.shape)
    out[..., 1:4] = v * scale[..., None]
    turn = small & (r[..., 0] < 0)
    out[..., 1:4] = np.where(turn[..., None], np.array([np.pi, 0.0, 0.0]), out[..., 1:4])
    out[..., 5:8] = 0.5 * translation(h)
    return out


def exp(g: ArrayLike) -> Array:
    r"""Exponential of pure dual quaternions ``g = p + eps d``: ``r + eps d r`` with ``r = exp p``.

    The inverse of :func:`log`: ``exp(log h) = h`` for every unit dual quaternion ``h``.
    """
    g = _as(g, 8, "g")
    p = g[..., 1:4]
    a = np.linalg.norm(p, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        sinc = np.where(a > 1e-12, np.sin(a) / np.where(a > 1e-12, a, 1.0), 1.0 - a * a / 6.0)
    r = np.concatenate([np.cos(a)[..., None], p * sinc[..., None]], axis=-1)
    d = np.concatenate([np.zeros(g.shape[:-1] + (1,)), g[..., 5:8]], axis=-1)
    return np.concatenate([r, qmul(d, r)], axis=-1)


def error(h: ArrayLike, h_d: ArrayLike) -> Array:
    r"""The invariant error of Eq. (4): ``e = 1 - h* h_d``; ``e = 0`` iff ``h = h_d``."""
    return ONE - mul(conj(h), h_d)


#: ``H8-(x) C8`` is linear in ``x``: ``H8-(x) C8 = (x @ HMC).reshape(..., 8, 8)`` (entries 0 and
#: +-1, so exact). ``vec(y* x) = H8-(x) C8 vec y``: the error ``1 - h* h_d`` and ``N`` both use it.
HMC: Array = np.stack([(hminus(np.eye(8)[j]) * np.diag(C8)).ravel() for j in range(8)])
HMC.setflags(write=False)
_HMC_T = np.ascontiguousarray(HMC.T)
_HMC_T.setflags(write=False)


def hminus_c8(x: Array) -> Array:
    """``H8-(x) C8`` (8, 8) of one dual quaternion ``x`` (8,): ``vec(y* x) = H8-(x) C8 vec y``."""
    return _HMC_T.dot(x).reshape(8, 8)  # ndarray.dot: the product, less call overhead
