r"""The one sign rule: which of the two unit dual quaternions ``h`` and ``-h`` of a pose is used.

A rotation has two unit quaternions, so every pose has two unit dual quaternions, and the
invariant error ``e = 1 - h* h_d`` (Eq. (4)) differs for ``h`` and ``-h`` (and ``h_d``, ``-h_d``).
Every place in dqlqr that chooses a sign calls this module:

- **The arm's pose** (:mod:`dqlqr.robot`): at a configuration on its own, the sign of the product
  of the joints' dual quaternions along the chain (DQ Robotics' ``fkm``, whose numbers the
  paper's are). Along a motion the closed loop keeps the pose **continuous**: each pose is taken
  on the side of the previous one (:func:`continuous`), the chain product deciding only the
  first.
- **The reference against the start** (:func:`reference_sign`): a reference that starts on the
  far side of ``h(q_0)`` is negated, so the controller turns the short way.
- **Sampled orientations** (:func:`continuous_rows`): rows of a sampled reference are made
  sign-continuous and the first row's sign is fixed, so flipping the sign of any rows of a file
  changes nothing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import TrajectoryError

Array = NDArray[np.float64]

#: ``|dot|`` below this decides no sign (a pose 180 degrees away, or a zero component).
TOLERANCE = 1e-9


def continuous(h: Array, h_prev: Array) -> Array:
    """The signs ``(m,)`` (``+1`` or ``-1``) that put each pose ``h (m, 8)`` on the side of
    ``h_prev (m, 8)``: ``-1`` where the rotation parts have ``h . h_prev < 0``."""
    dot = (h[:, :4] * h_prev[:, :4]).sum(axis=1)
    return np.where(dot < 0.0, -1.0, 1.0)


def reference_sign(
    h0: ArrayLike, h_d0: ArrayLike, dh_d0: ArrayLike | None = None, tol: float = TOLERANCE
) -> Array:
    """``-1`` where the reference must be negated to start on the start pose's side, else ``1``.

    ``h0`` is one start pose (8,) or one per run (m, 8); the result has the shape ``h0[..., 0]``.
    Rotation parts only: the reference is on the far side when ``h0 . h_d(0) < -tol``. At a tie
    (``|h0 . h_d(0)| <= tol``: the start is exactly 180 degrees away, as the paper's) the side
    the reference is moving onto decides, ``h0 . dh_d(0)``; when that is within ``tol`` of zero
    too, the reference is kept. Negating ``h_d`` negates both tests, so a reference and its
    negation always end up the same.
    """
    a = np.asarray(h0, dtype=np.float64)[..., :4]
    d = a @ np.asarray(h_d0, dtype=np.float64)[:4]
    if dh_d0 is not None:
        d = np.where(np.abs(d) <= tol, a @ np.asarray(dh_d0, dtype=np.float64)[:4], d)
    return np.where(d < -tol, -1.0, 1.0)


def first_sign(q: Array) -> float:
    """+1 or -1 so that the first component of ``q`` with magnitude > ``TOLERANCE`` becomes
    positive."""
    for c in q:
        if abs(c) > TOLERANCE:
            return 1.0 if c > 0 else -1.0
    return 1.0


def continuous_rows(q: Array, reference: ArrayLike | None = None) -> Array:
    """Rows ``q (K, 4)`` flipped so consecutive dot products are ``>= 0``, then the first row's
    sign fixed: on the side of ``reference`` (a quaternion (4,) or a pose (8,)) when given and
    decisive, else so that its first component of magnitude > ``TOLERANCE`` is positive."""
    dots = np.sum(q[1:] * q[:-1], axis=1)
    signs = np.cumprod(np.concatenate([[1.0], np.where(dots < 0.0, -1.0, 1.0)]))
    q = q * signs[:, None]
    first = q[0]
    sign = first_sign(first)
    if reference is not None:
        ref = np.asarray(reference, dtype=np.float64).reshape(-1)
        if ref.shape not in ((4,), (8,)) or not np.all(np.isfinite(ref)):
            raise TrajectoryError(
                f"sign_reference: expected a quaternion (4,) or a pose (8,), got shape {ref.shape}"
            )
        d = float(np.dot(first, ref[:4]))
        if abs(d) > TOLERANCE:
            sign = 1.0 if d > 0 else -1.0
    return np.asarray(q * sign, dtype=np.float64)
