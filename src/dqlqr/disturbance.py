r"""Modelled disturbances of the error dynamics: a base that drifts with a known twist.

The paper's error dynamics ``de/dt = A e + u + c`` (Eq. (5)) take any modelled additive term;
the planner handles it by adding it to ``A`` and ``c``. The example here is a robot whose base
moves: the tool pose is ``h(t) = h_b(t) FK(q)`` with the base pose ``h_b(t)`` known.

With the base twist ``xi_b`` (world axes, ``dh_b/dt = (1/2) xi_b h_b``) the tool moves by
``dh/dt = (1/2) xi_b h + h_b J qdot``. In the error ``e = 1 - h* h_d`` the drift term is
``-vec((1/2 xi_b h)* h_d)``; eliminating ``h`` with ``h* = h_d* - e h_d*`` gives, for
``g = h_d* xi_b* h_d``,

    ``de/dt = (A + (1/2) H8-(g)) e + u + (c - (1/2) vec g)``,

exactly (no linearisation): ``dA = (1/2) H8-(g)``, ``dc = -(1/2) vec g``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError

Array = NDArray[np.float64]


class BaseDrift:
    r"""The robot base translates at ``linear`` (m/s) and turns at ``angular`` (rad/s), world axes.

    The base starts at the identity: ``h_b(t) = r(t) + eps (1/2) p(t) r(t)`` with
    ``p(t) = v t`` and ``r(t) = cos(|w| t/2) + sin(|w| t/2) w/|w|`` (turning about its own
    origin). Its twist is ``xi_b = w + eps (v + p x w)``.
    """

    def __init__(self, linear: ArrayLike = (0.0, 0.0, 0.0), angular: ArrayLike = (0.0, 0.0, 0.0)):
        self.linear = _vec3(linear, "disturbance.linear")
        self.angular = _vec3(angular, "disturbance.angular")

    @property
    def is_zero(self) -> bool:
        """Whether the base does not move at all."""
        return not (np.any(self.linear) or np.any(self.angular))

    def pose(self, t: ArrayLike) -> Array:
        """The base pose ``h_b(t)``, shape ``shape(t) + (8,)``."""
        t = np.asarray(t, dtype=float)
        w = self.angular
        speed = float(np.linalg.norm(w))
        half = 0.5 * speed * t
        axis = w / speed if speed > 0 else np.zeros(3)
        r = np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axis], axis=-1)
        return dq.from_pose(r, t[..., None] * self.linear)

    def twist(self, t: ArrayLike) -> Array:
        """The base twist ``xi_b = w + eps (v + p x w)`` (8,) per time, world axes."""
        t = np.asarray(t, dtype=float)
        p = t[..., None] * self.linear
        xi = np.zeros(t.shape + (8,))
        xi[..., 1:4] = self.angular
        xi[..., 5:8] = self.linear + np.cross(p, self.angular)
        return xi

    def error_terms(self, t: ArrayLike, h_d: ArrayLike) -> tuple[Array, Array]:
        """``(dA, dc)`` to add to the error dynamics (module docstring), batched over ``t``."""
        g = dq.mul(dq.mul(dq.conj(h_d), dq.conj(self.twist(t))), h_d)
        return 0.5 * dq.hminus(g), -0.5 * g

    def describe(self) -> dict[str, Any]:
        """JSON-able description for metadata."""
        return {
            "kind": "base_drift",
            "linear": self.linear.tolist(),
            "angular": self.angular.tolist(),
        }


def _vec3(v: ArrayLike, name: str) -> Array:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError.about(name, f"expected 3 finite numbers, got {v!r}")
    return arr
