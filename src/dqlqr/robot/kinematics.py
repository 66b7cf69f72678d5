r"""Robots from URDF: the unit dual quaternion pose and the 8xn dual quaternion Jacobian.

Pinocchio computes forward kinematics and the geometric Jacobian; this module turns them into
the paper's quantities:

- the pose ``h = r + eps (1/2) t r`` of the tool frame in the world, and
- the pose Jacobian ``J`` (8 x nv) with ``vec(dh/dt) = J qdot`` (Eq. (2)),

    ``J = (1/2) H8-(h) [0; Jw; 0; Jv + p x Jw]``,

from Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame Jacobian ``[Jv; Jw]`` (velocity of the frame
origin and angular velocity, both in world axes): ``dh/dt = (1/2) xi h`` with the twist
``xi = w + eps (pdot + p x w)``.

**The sign of h.** A rotation has two unit quaternions and the invariant error ``1 - h* h_d``
differs for ``h`` and ``-h``. Pinocchio gives rotation matrices, so the sign is ours to choose.
We follow DQ Robotics, whose numbers the paper's are: ``h`` is the product of the joints' dual
quaternions along the chain, each joint contributing its fixed placement (sign fixed once, when
the model is loaded) times its motion ``cos(q/2) + sin(q/2) axis``. That product is a
continuous (smooth) function of ``q``; it flips sign when a revolute joint turns by 2 pi, as
the geometry of rotations requires. In code: Pinocchio gives the rotation, the half-angle
chain product of the rotation quaternions (cheap, rotation only) gives the sign.
Joints without a half-angle (spherical, free-flyer, planar) contribute the quaternion of their
motion with non-negative scalar part; for continuous joints stored as ``(cos, sin)`` the angle
is taken in ``(-pi, pi]``. On such joints ``pose`` is continuous except where that choice wraps.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr import rows, sign
from dqlqr.errors import FrameNotFound, InputError

Array = NDArray[np.float64]


# Half-angle chain element kinds.
_FIXED, _REVOLUTE, _UNBOUNDED, _OTHER = 0, 1, 2, 3


@dataclass
class _ChainLink:
    joint_id: int
    placement: tuple[float, float, float, float]  # rotation quaternion of the joint placement
    kind: int
    idx_q: int
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass
class Robot:
    """A Pinocchio model with a tool frame: the pose and pose Jacobian of the paper.

    Build one with :func:`load_robot`. ``model``/``data`` are Pinocchio's; ``visual_model`` and
    ``collision_model`` (may be ``None``) are used for playback; ``visual_error`` says why a
    URDF's meshes could not be loaded (playback then draws joint frames).

    **Pickling** (``multiprocessing``, joblib, a Dask task of your own) keeps everything but
    the meshes: Pinocchio's geometry models of an example-robot-data arm pickle to 187 MB (UR5)
    and 255 MB (Panda) in 10-16 s, the rest to about 0.2 MB. An unpickled robot computes the
    same kinematics, bit for bit, with ``visual_model`` and ``collision_model`` None and
    ``visual_error`` saying so; ``robot_from_spec(robot.spec())`` loads them again.
    """

    model: Any
    frame: str
    name: str = "robot"
    urdf_path: Path | None = None
    package_dirs: tuple[str, ...] = ()
    visual_model: Any = None
    collision_model: Any = None
    home: Array | None = None
    locked_joints: tuple[str, ...] = ()
    builtin: bool = False  # loaded by name: spec() then records the name, not the file
    visual_error: str | None = None
    data: Any = field(init=False, repr=False)
    frame_id: int = field(init=False)
    _chain: list[_ChainLink] = field(init=False, repr=False)
    _tool_quat: tuple[float, float, float, float] = field(init=False, repr=False)
    _links: tuple[_Link, ...] = field(init=False, repr=False)
    _chain_vectorised: bool = field(init=False, repr=False)
    _forests: dict[int, _Forest] = field(init=False, repr=False)
    _off_chain: NDArray[np.intp] = field(init=False, repr=False)
    _nq: int = field(init=False, repr=False)
    _forest_size: int = field(init=False, repr=False)
    _nv: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        import pinocchio as pin

        if not self.model.existFrame(self.frame):
            names = [f.name for f in self.model.frames if f.name != "universe"]
            close = difflib.get_close_matches(self.frame, names, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise FrameNotFound(
                f"frame {self.frame!r} is not in robot {self.name!r}.{hint} "
                f"Frames that exist: {', '.join(names)}",
                frames=names,
                value=self.frame,
            )
        self.data = self.model.createData()
        self._nq, self._nv = int(self.model.nq), int(self.model.nv)
        self.frame_id = int(self.model.getFrameId(self.frame))
        self._world = pin.ReferenceFrame.WORLD
        self._build_chain()
        self._forests = {}
        self._forest_size = max(1, _FOREST_DOFS // (self._nv + 3))
        support = self.model.supports[int(self.model.frames[self.frame_id].parentJoint)]
        carried = {
            int(self.model.joints[j].idx_v) + d
            for j in list(support)[1:]
            for d in range(self.model.joints[j].nv)
        }
        self._off_chain = np.array([v for v in range(self.nv) if v not in carried], dtype=np.intp)

    def __getstate__(self) -> dict[str, Any]:
        """What a pickle keeps: all but the geometry models (class docstring), and none of the
        caches (the batched kinematics' forests are built again when first used)."""
        state = dict(self.__dict__)
        if state.get("visual_model") is not None or state.get("collision_model") is not None:
            state["visual_model"] = state["collision_model"] = None
            state["visual_error"] = (
                "the meshes are not pickled with the robot (hundreds of MB); "
                "dqlqr.robot.robot_from_spec(robot.spec()) loads them again"
            )
        state["_forests"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    # ----------------------------------------------------------------- description

    @property
    def nq(self) -> int:
        """Size of the configuration vector ``q``."""
        return self._nq

    @property
    def nv(self) -> int:
        """Number of joint velocities (columns of the Jacobian)."""
        return self._nv

    @property
    def lower_limits(self) -> Array:
        """Joint position lower limits (nq,), rad or m (``-inf`` where unbounded)."""
        return np.asarray(self.model.lowerPositionLimit, dtype=float).copy()

    @property
    def upper_limits(self) -> Array:
        """Joint position upper limits (nq,)."""
        return np.asarray(self.model.upperPositionLimit, dtype=float).copy()

    @property
    def velocity_limits(self) -> Array:
        """Joint velocity limits (nv,), rad/s or m/s."""
        return np.asarray(self.model.velocityLimit, dtype=float).copy()

    @property
    def joint_names(self) -> list[str]:
        """Names of the movable joints, in configuration order."""
        return [str(n) for n in list(self.model.names)[1:]]

    def neutral(self) -> Array:
        """Pinocchio's neutral configuration (all zeros for revolute arms)."""
        return np.asarray(_pinocchio().neutral(self.model), dtype=float)

    def random_configuration(self, seed: int | np.random.Generator | None = None) -> Array:
        """A configuration drawn uniformly within the joint limits (bounded to +-pi if infinite)."""
        rng = np.random.default_rng(seed)
        lo = np.where(np.isfinite(self.lower_limits), self.lower_limits, -math.pi)
        hi = np.where(np.isfinite(self.upper_limits), self.upper_limits, math.pi)
        lo, hi = np.maximum(lo, -4 * math.pi), np.minimum(hi, 4 * math.pi)
        q = self.neutral()
        # sample a tangent step from neutral, so continuous joints (nq != nv) stay normalised
        if self.nq == self.nv:
            return np.asarray(rng.uniform(lo, hi), dtype=float)
        v = rng.uniform(-math.pi, math.pi, self.nv)
        return self.integrate(q, v)

    def integrate(self, q: ArrayLike, v: ArrayLike) -> Array:
        """``q (+) v``: the configuration reached from ``q`` along the tangent vector ``v`` (nv,).

        ``pin.integrate``, right also for joints with ``nq != nv`` (continuous, free-flyer).
        """
        qv = self.check_q(q)
        vv = _check_vector(v, self.nv, "v")
        return np.asarray(_pinocchio().integrate(self.model, qv, vv), dtype=float)

    def advance(self, q: Array, v: Array) -> Array:
        """:meth:`integrate` without the checks, for loops whose ``q`` and ``v`` are known good
        (float arrays of shape (nq,) and (nv,), finite)."""
        return np.asarray(_pinocchio().integrate(self.model, q, v), dtype=float)

    def advance_many(self, q: Array, v: Array) -> Array:
        """:meth:`advance` for ``m`` configurations at once: ``q (m, nq)``, ``v (m, nv)``.

        On an arm whose joints all have one coordinate (``nq == nv``: revolute, prismatic),
        ``pin.integrate`` is plain addition, and so is this; otherwise one Pinocchio call per row.
        """
        if self.nq == self.nv:
            return q + v
        return np.array(
            [_pinocchio().integrate(self.model, qi, vi) for qi, vi in zip(q, v, strict=True)]
        )

    def difference(self, q0: ArrayLike, q1: ArrayLike) -> Array:
        """The tangent vector ``v`` (nv,) with ``integrate(q0, v) = q1`` (``pin.difference``)."""
        return np.asarray(
            _pinocchio().difference(self.model, self.check_q(q0, "q0"), self.check_q(q1, "q1")),
            dtype=float,
        )

    def check_q(self, q: ArrayLike, name: str = "q") -> Array:
        """``q`` as a float array of shape (nq,), or an :class:`InputError` saying what is wrong.

        On an arm with continuous joints (``nq != nv``), ``q`` may also be ``nv`` joint angles,
        converted by :meth:`configuration`; an ``nq``-long ``q`` must have a unit ``(cos, sin)``
        pair for each continuous joint (within ``1e-6``; the error names the joint).
        """
        if self.nq != self.nv and np.shape(q) == (self.nv,):
            return self.configuration(q, name)
        arr = _check_vector(q, self.nq, name, robot=self.name, angles=self.nv)
        for joint, i in self._unit_pairs():
            norm = math.hypot(arr[i], arr[i + 1])
            if abs(norm - 1.0) > UNIT_PAIR_TOLERANCE:
                raise InputError.about(
                    name,
                    f"entries {i}, {i + 1} are the (cos, sin) pair of the continuous "
                    f"joint {joint!r} of robot {self.name!r}, [{arr[i]:.6g}, {arr[i + 1]:.6g}] "
                    f"has norm {norm:.6g}, expected 1; or give {self.nv} joint angles (rad), one "
                    "per joint",
                )
            arr[i : i + 2] /= norm
        return arr

    def configuration(self, angles: ArrayLike, name: str = "angles") -> Array:
        r"""The configuration ``q`` (nq,) of ``nv`` joint angles (rad, or m for prismatic joints).

        A revolute or prismatic joint's coordinate is its angle; a continuous joint (Pinocchio
        stores it as a point on the unit circle) gets ``(cos theta, sin theta)``. In general
        ``q = integrate(neutral, angles)``, the configuration reached from Pinocchio's neutral
        one along the tangent vector ``angles``; :meth:`angles` is the inverse.
        """
        v = _check_vector(angles, self.nv, name, robot=self.name)
        return np.asarray(_pinocchio().integrate(self.model, self.neutral(), v), dtype=float)

    def angles(self, q: ArrayLike) -> Array:
        """The ``nv`` joint angles of ``q`` (continuous in ``(-pi, pi]``): ``q (-) neutral``."""
        qv = self.check_q(q)
        return np.asarray(_pinocchio().difference(self.model, self.neutral(), qv), dtype=float)

    def _unit_pairs(self) -> list[tuple[str, int]]:
        """``(joint name, index in q)`` of each joint stored as a ``(cos, sin)`` pair."""
        return [
            (str(self.model.names[j.id]), int(j.idx_q))
            for j in list(self.model.joints)[1:]
            if j.nq == 2 and j.nv == 1
        ]

    def coordinate_names(self) -> tuple[list[str], list[str]]:
        """Names of the entries of ``q`` (nq) and of ``qdot`` (nv), by joint.

        A one-coordinate joint's entry is its name; a continuous joint's pair is
        ``<name>.cos``, ``<name>.sin``; other multi-coordinate joints get ``<name>.0``, ...
        """
        qn: list[str] = []
        vn: list[str] = []
        for j in list(self.model.joints)[1:]:
            jn = str(self.model.names[j.id])
            if j.nq == 1:
                qn.append(jn)
            elif j.nq == 2 and j.nv == 1:
                qn += [f"{jn}.cos", f"{jn}.sin"]
            else:
                qn += [f"{jn}.{i}" for i in range(j.nq)]
            vn += [jn] if j.nv == 1 else [f"{jn}.{i}" for i in range(j.nv)]
        return qn, vn

    def describe_joints(self) -> list[dict[str, Any]]:
        """Each movable joint: name, Pinocchio type, ``q``/``qdot`` indices and its limits."""
        out = []
        lo, hi, vel = self.lower_limits, self.upper_limits, self.velocity_limits
        for j in list(self.model.joints)[1:]:
            short = str(j.shortname())
            continuous = j.nq == 2 and j.nv == 1
            kind = (
                "continuous"
                if continuous
                else "revolute"
                if "JointModelR" in short
                else "prismatic"
                if "JointModelP" in short
                else short
            )
            iq, iv = int(j.idx_q), int(j.idx_v)
            out.append(
                {
                    "name": str(self.model.names[j.id]),
                    "type": kind,
                    "pinocchio": short,
                    "q_index": iq,
                    "v_index": iv,
                    "lower": None if continuous else _finite_or_none(lo[iq]),
                    "upper": None if continuous else _finite_or_none(hi[iq]),
                    "velocity": _finite_or_none(vel[iv]),
                }
            )
        return out

    def moving_frames(self) -> list[str]:
        """The frames some joint moves (candidates for the tool frame)."""
        return [f.name for f in self.model.frames if int(f.parentJoint) != 0]

    def __repr__(self) -> str:
        urdf = "" if self.builtin or self.urdf_path is None else f", urdf={self.urdf_path.name!r}"
        return f"Robot({self.name!r}{urdf}, frame={self.frame!r}, nv={self.nv}, nq={self.nq})"

    def spec(self) -> dict[str, Any]:
        """A JSON-able description from which :func:`robot_from_spec` loads this robot again."""
        if self.builtin:
            return {"name": self.name, "frame": self.frame}
        out: dict[str, Any] = {
            "name": self.name,
            "urdf": str(self.urdf_path) if self.urdf_path else None,
            "frame": self.frame,
            "package_dirs": list(self.package_dirs),
        }
        if self.locked_joints:
            out["locked_joints"] = list(self.locked_joints)
        return out

    # ------------------------------------------------------------------ kinematics

    def placement(self, q: ArrayLike) -> Any:
        """The tool frame's placement in the world, a :class:`pinocchio.SE3` (a copy)."""
        qv = self.check_q(q)
        _pinocchio().framesForwardKinematics(self.model, self.data, qv)
        return self.data.oMf[self.frame_id].copy()

    def pose(self, q: ArrayLike, side_of: ArrayLike | None = None) -> Array:
        """The tool pose ``h = r + eps (1/2) t r`` (8,): a pure function of ``q`` (and
        ``side_of``).

        Its sign (:mod:`dqlqr.sign`) is the chain product's, or, given the pose ``side_of``
        (8,) (the previous one, in a loop), the one on its side: the same along a motion of
        small steps, and cheaper.
        """
        qv, ql = self._checked(q)
        pin = _pinocchio()
        pin.forwardKinematics(self.model, self.data, qv)
        xyzquat = pin.SE3ToXYZQUAT(pin.updateFramePlacement(self.model, self.data, self.frame_id))
        return np.array(_signed_pose(xyzquat.tolist(), self._side(qv, ql, side_of)))

    def pose_jacobian(self, q: ArrayLike) -> Array:
        """The pose Jacobian ``J`` (8, nv) with ``vec(dh/dt) = J qdot``."""
        return self.pose_and_jacobian(q)[1]

    def pose_and_jacobian(
        self, q: ArrayLike, side_of: ArrayLike | None = None
    ) -> tuple[Array, Array]:
        r"""``(h, J)`` in one forward kinematics pass; a pure function of ``q`` (and ``side_of``,
        as :meth:`pose`).

        ``J = (1/2) H8-(h) [0; Jw; 0; Jv + p x Jw]`` (the twist ``xi = w + eps (pdot + p x w)``
        mapped through ``vec(dh/dt) = (1/2) H8-(h) vec xi``). Pinocchio's ``WORLD`` Jacobian has
        the linear rows ``Jv + p x Jw`` already (the velocity of the point at the world origin),
        so ``J = K(h) [Jv + p x Jw; Jw]`` with the 8x6 matrix
        ``K(h) = (1/2) H8-(h)[:, (5, 6, 7, 1, 2, 3)]``, linear in ``h`` (one product with a
        constant).
        """
        qv, ql = self._checked(q)
        pin = _pinocchio()
        J6 = pin.computeFrameJacobian(self.model, self.data, qv, self.frame_id, self._world)
        # a WORLD Jacobian runs forward kinematics but leaves data.oMf as it was
        xyzquat = pin.SE3ToXYZQUAT(pin.updateFramePlacement(self.model, self.data, self.frame_id))
        h = np.array(_signed_pose(xyzquat.tolist(), self._side(qv, ql, side_of)))
        # ndarray.dot, not @: the same BLAS product of small matrices, half the call overhead;
        # the reshape for one joint (Pinocchio then gives a vector)
        return h, _JKT.dot(h).reshape(8, 6).dot(J6.reshape(6, self._nv))

    def _checked(self, q: ArrayLike) -> tuple[Array, list[float]]:
        """``q`` checked (:meth:`check_q`) and as a list; one cheap test on the common way."""
        if q.__class__ is np.ndarray and q.dtype == _F8 and q.shape == (self._nq,):
            ql = q.tolist()
            s = sum(ql)
            if s - s == 0.0:  # NaN or infinity in q make it NaN
                return q, ql
        qv = self.check_q(q)
        return qv, qv.tolist()

    def _side(
        self, q: Array, ql: list[float], side_of: ArrayLike | None
    ) -> tuple[float, float, float, float] | list[float]:
        if side_of is None:
            return self._chain_floats(q, ql)
        if side_of.__class__ is np.ndarray and side_of.shape == (8,):
            return side_of[:4].tolist()
        side = np.asarray(side_of, dtype=np.float64)
        if side.shape != (8,):
            raise InputError.about(
                "side_of", f"expected a pose of shape (8,), got shape {side.shape}"
            )
        return side[:4].tolist()

    def pose_and_jacobian_many(
        self, q: ArrayLike, side_of: ArrayLike | None = None
    ) -> tuple[Array, Array]:
        """``(h, J)`` of ``m`` configurations ``q (m, nq)``: ``(m, 8)`` and ``(m, 8, nv)``.

        One Pinocchio call (``computeJointJacobians``) for up to 8 configurations (of a 6-joint
        arm) at a time, on a model of that many copies of the arm side by side
        (:class:`_Forest`), the rest vectorised; each row is computed as it would be alone, bit
        for bit. Signs: each pose is taken on the side of the row of ``side_of (m, 8)``
        (:func:`dqlqr.sign.continuous`: what a closed loop wants from one step to the next, and
        the cheapest), or, without ``side_of``, the chain product's (as :meth:`pose`).
        """
        Q = np.asarray(q, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[1] != self._nq:
            raise InputError.about(
                "q",
                f"expected configurations of shape (m, {self.nq}) for robot {self.name!r}, "
                f"got shape {Q.shape}",
            )
        if not math.isfinite(float(Q.sum())):
            raise InputError.about("q", f"not finite (NaN or infinity) for robot {self.name!r}")
        m = Q.shape[0]
        # (6, m, nv + 3): each configuration's WORLD Jacobian and its three probe columns
        k = self._forest_size
        if m <= k:
            W = self._forest(m).jacobians(Q)
        else:
            full = m - m % k
            parts = self._forest(k).jacobians_of_many(Q[:full])
            if full < m:
                parts.append(self._forest(m - full).jacobians(Q[full:]))
            W = np.concatenate(parts, axis=1)
        nv = self._nv
        probes = W[:, :, nv:].transpose(1, 2, 0)  # (m, 3, 6): probe c's column [t x a_c; a_c]
        R = probes[:, :, 3:].transpose(0, 2, 1)  # the tool's axes a_c: the columns of R
        # t = (1/2) sum_c a_c x (t x a_c) = vee of (1/2) sum_c a_c (t x a_c)^T, and Shepperd:
        # the largest of 4 x^2, 4 y^2, 4 z^2, 4 w^2 and its row of 4 q q^T, all linear in R
        # and in sum_c a_c (t x a_c)^T: one product with a constant
        RB = np.concatenate((R.reshape(m, 9), (R @ probes[:, :, :3]).reshape(m, 9)), axis=1)
        PT = rows.matmul(RB, _QUAT_T)
        P = PT[:, :16] + _QUAT_ONE
        t = PT[:, 16:]
        rows_m = np.arange(m)
        big = P[:, ::5].argmax(axis=1)
        P = P.reshape(m, 4, 4)[rows_m, big]
        quat = P * (0.5 / np.sqrt(P[rows_m, big]))[:, None]  # (x, y, z, w), Pinocchio's order
        # h = r + eps (1/2) t r, linear in the quaternion and bilinear in (t, quaternion): one
        # product of [quaternion, t (x) quaternion] with a constant
        z = np.concatenate((quat, (t[:, :, None] * quat[:, None, :]).reshape(m, 12)), axis=1)
        h = rows.matmul(z, _POSE)
        if side_of is not None:
            side = np.asarray(side_of, dtype=np.float64)[:, :4]
        elif self._chain_vectorised:
            side = self._chain_many(Q)
        else:
            side = np.array([self._chain_floats(qi) for qi in Q])
        h *= sign.continuous(h, side)[:, None]
        J6 = W[:, :, :nv].transpose(1, 0, 2)
        if self._off_chain.size:  # a branch that does not carry the tool: not in its Jacobian
            J6 = J6.copy()
            J6[:, :, self._off_chain] = 0.0
        return h, rows.matmul(h, JK).reshape(m, 8, 6) @ J6

    def _forest(self, n: int) -> _Forest:
        """The forest (:class:`_Forest`) for ``n`` configurations: of the next power of two
        copies (a few models per robot, each built once)."""
        k = min(1 << (n - 1).bit_length(), self._forest_size)
        forest = self._forests.get(k)
        if forest is None:
            forest = self._forests[k] = _Forest(self.model, self.frame_id, k)
        return forest

    def chain_quaternion(self, q: ArrayLike) -> Array:
        """The rotation part (4,) of the product of the joints' dual quaternions along the
        chain: what fixes the sign of :meth:`pose` (module docstring)."""
        return np.array(self._chain_floats(self.check_q(q)))

    # ------------------------------------------------------------- sign of h

    def _chain_floats(
        self, q: Array, ql: list[float] | None = None
    ) -> tuple[float, float, float, float]:
        if not self._chain_vectorised:
            _pinocchio().forwardKinematics(self.model, self.data, q)  # liMi for the other joints
            return self._sign_quaternion(q)
        return _chain_product(self._links, self._tool_quat, q.tolist() if ql is None else ql)

    def _chain_many(self, Q: Array) -> Array:
        """The chain quaternions (m, 4) of revolute chains, vectorised over the rows of ``Q``."""
        m = Q.shape[0]
        r = np.zeros((m, 4))
        r[:, 0] = 1.0
        for f0, f1, f2, f3, a0, a1, a2, a3, i, unbounded in self._links:
            half = 0.5 * (np.arctan2(Q[:, i + 1], Q[:, i]) if unbounded else Q[:, i])
            c, s = np.cos(half), np.sin(half)
            g = np.stack((c * f0 + s * a0, c * f1 + s * a1, c * f2 + s * a2, c * f3 + s * a3), 1)
            r = dq.qmul(r, g)
        return dq.qmul(r, np.asarray(self._tool_quat))

    def _build_chain(self) -> None:
        """The chain of joint rotations from the root to the tool frame, for the sign of ``h``.

        Read from the URDF when there is one: each ``<origin rpy>`` becomes the quaternion
        ``qz(yaw/2) qy(pitch/2) qx(roll/2)`` with half angles, as a DH table would give it
        (Pinocchio keeps only the matrix, which loses the sign). Without a URDF, Pinocchio's
        placements with non-negative scalar part are used.
        """
        chain = _urdf_chain(self.urdf_path, self.frame, self.model) if self.urdf_path else None
        if chain is None:
            chain = self._pinocchio_chain()
        # fold consecutive fixed rotations into the next link's placement
        folded: list[_ChainLink] = []
        pending = (1.0, 0.0, 0.0, 0.0)
        for link in chain:
            pending = _qmul_t(pending, link.placement)
            if link.kind == _FIXED:
                continue
            folded.append(_ChainLink(link.joint_id, pending, link.kind, link.idx_q, link.axis))
            pending = (1.0, 0.0, 0.0, 0.0)
        self._chain = folded
        self._tool_quat = pending
        self._chain_vectorised = all(lk.kind in (_REVOLUTE, _UNBOUNDED) for lk in folded)
        self._links = tuple(
            (
                *lk.placement,
                *_qmul_t(lk.placement, (0.0, *lk.axis)),
                lk.idx_q,
                lk.kind == _UNBOUNDED,
            )
            for lk in folded
        )

    def _pinocchio_chain(self) -> list[_ChainLink]:
        model = self.model
        frame = model.frames[self.frame_id]
        support = [int(j) for j in model.supports[int(frame.parentJoint)]][1:]
        chain = []
        for j in support:
            jm = model.joints[j]
            kind, axis = _joint_kind(jm.shortname(), np.asarray(getattr(jm, "axis", [0, 0, 1])))
            chain.append(
                _ChainLink(
                    j, _quat_tuple(model.jointPlacements[j].rotation), kind, int(jm.idx_q), axis
                )
            )
        chain.append(_ChainLink(0, _quat_tuple(frame.placement.rotation), _FIXED, 0))
        return chain

    def _sign_quaternion(self, q: Array) -> tuple[float, float, float, float]:
        """The rotation part of the product of the joint dual quaternions (module docstring)."""
        r = (1.0, 0.0, 0.0, 0.0)
        for link in self._chain:
            r = _qmul_t(r, link.placement)
            if link.kind == _REVOLUTE:
                half = 0.5 * float(q[link.idx_q])
                s = math.sin(half)
                ax = link.axis
                r = _qmul_t(r, (math.cos(half), s * ax[0], s * ax[1], s * ax[2]))
            elif link.kind == _UNBOUNDED:
                half = 0.5 * math.atan2(float(q[link.idx_q + 1]), float(q[link.idx_q]))
                s = math.sin(half)
                ax = link.axis
                r = _qmul_t(r, (math.cos(half), s * ax[0], s * ax[1], s * ax[2]))
            elif link.kind == _OTHER:
                M = self.data.liMi[link.joint_id]
                motion = self.model.jointPlacements[link.joint_id].rotation.T @ M.rotation
                r = _qmul_t(r, _quat_tuple(motion))
        return _qmul_t(r, self._tool_quat)


#: ``K(h) = (1/2) H8-(h)[:, (5, 6, 7, 1, 2, 3)]`` is linear in ``h``: ``K.ravel() = h @ JK``.
JK = np.stack([0.5 * dq.hminus(np.eye(8)[j])[:, [5, 6, 7, 1, 2, 3]].ravel() for j in range(8)])
JK.setflags(write=False)
_JKT = np.ascontiguousarray(JK.T)  # (48, 8): ``K(h).ravel() = _JKT.dot(h)``
_JKT.setflags(write=False)


#: Degrees of freedom of a forest (:class:`_Forest`): Pinocchio's ``Data`` of a model of ``n``
#: of them holds tensors of ``n^3`` numbers (second-order derivatives), 28 MB at 72 (8 copies of
#: a 6-joint arm with its probes), 200 MB at 144; per configuration, 8 copies are as fast as 32.
_FOREST_DOFS = 80

#: ``P = R.ravel() @ _QUAT + _QUAT_ONE`` is the 4x4 matrix ``4 q q^T`` of the rotation ``R``'s
#: quaternion ``q = (x, y, z, w)`` (its entries are sums and differences of ``R``'s, and of 1).
_QUAT = np.zeros((9, 16))
_QUAT_ONE = np.zeros(16)
for (_a, _b), _terms in {
    (0, 0): ((0, 0, 1), (1, 1, -1), (2, 2, -1)),
    (1, 1): ((0, 0, -1), (1, 1, 1), (2, 2, -1)),
    (2, 2): ((0, 0, -1), (1, 1, -1), (2, 2, 1)),
    (3, 3): ((0, 0, 1), (1, 1, 1), (2, 2, 1)),
    (0, 1): ((0, 1, 1), (1, 0, 1)),
    (0, 2): ((0, 2, 1), (2, 0, 1)),
    (1, 2): ((1, 2, 1), (2, 1, 1)),
    (3, 0): ((2, 1, 1), (1, 2, -1)),
    (3, 1): ((0, 2, 1), (2, 0, -1)),
    (3, 2): ((1, 0, 1), (0, 1, -1)),
}.items():
    for _i, _j, _c in _terms:
        _QUAT[3 * _i + _j, 4 * _a + _b] = _QUAT[3 * _i + _j, 4 * _b + _a] = _c
    if _a == _b:
        _QUAT_ONE[5 * _a] = 1.0
_QUAT.setflags(write=False)
_QUAT_ONE.setflags(write=False)

#: ``[R.ravel(), B.ravel()] @ _QUAT_T = [4 q q^T - [1 on the diagonal], t]`` with
#: ``B = sum_c a_c (t x a_c)^T`` (``t = vee(B - B^T) / 2``, as ``sum_c a_c x (t x a_c) = 2 t``).
_QUAT_T = np.zeros((18, 19))
_QUAT_T[:9, :16] = _QUAT
for _i, (_j, _k) in enumerate(((1, 2), (2, 0), (0, 1))):
    _QUAT_T[9 + 3 * _j + _k, 16 + _i] = 0.5
    _QUAT_T[9 + 3 * _k + _j, 16 + _i] = -0.5
_QUAT_T.setflags(write=False)


class _Forest:
    r"""``k`` copies of an arm side by side in one Pinocchio model: kinematics of ``k``
    configurations in one call.

    Copy ``c`` repeats the arm's joints (its configuration occupies ``q[c (nq + 3) :][:nq]``) and
    adds three revolute "probe" joints about the x, y and z axes of the tool frame, at the tool
    frame, held at zero (they move nothing). ``pin.computeJointJacobians`` then gives, in its
    ``WORLD`` Jacobian, each copy's arm columns (the tool's ``WORLD`` frame Jacobian of that
    configuration, the same numbers as ``computeFrameJacobian``) and, as the probes' columns
    ``[t x a; a]``, the tool's axes ``a`` (the columns of its rotation ``R``) and, from their
    moments, its position ``t = (1/2) sum_a a x (t x a)``. The copies share no joint, so each is
    computed exactly as it would be alone.
    """

    def __init__(self, model: Any, frame_id: int, k: int) -> None:
        pin = _pinocchio()
        frame = model.frames[frame_id]
        parent = int(frame.parentJoint)
        forest = pin.Model()
        for c in range(k):
            ids = {0: 0}
            for j in range(1, model.njoints):
                ids[j] = forest.addJoint(
                    ids[int(model.parents[j])],
                    model.joints[j],
                    model.jointPlacements[j],
                    f"{c}/{model.names[j]}",
                )
            probes = (pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ())
            for axis, probe in zip("xyz", probes, strict=True):
                forest.addJoint(ids[parent], probe, frame.placement, f"{c}/probe_{axis}")
        self.model, self.data = forest, forest.createData()
        self.k, self.nq, self.nv = k, int(model.nq), int(model.nv)
        self.q = np.zeros((k, self.nq + 3))
        self._flat = self.q.reshape(-1)
        self._jacobians = pin.computeJointJacobians

    def jacobians(self, Q: Array) -> Array:
        """The ``WORLD`` Jacobian ``(6, n, nv + 3)`` of the configurations ``Q (n <= k, nq)``
        (the copies beyond ``n`` repeat the last configuration)."""
        n = Q.shape[0]
        self.q[:n, : self.nq] = Q
        if n < self.k:
            self.q[n:, : self.nq] = Q[-1]
        W = np.asarray(self._jacobians(self.model, self.data, self._flat))
        return W.reshape(6, self.k, self.nv + 3)[:, :n]

    def jacobians_of_many(self, Q: Array) -> list[Array]:
        """:meth:`jacobians` of ``Q (j k, nq)``, ``k`` configurations a call: ``j`` arrays."""
        model, data, jacobians, k = self.model, self.data, self._jacobians, self.k
        shape = (6, k, self.nv + 3)
        q = np.zeros((Q.shape[0] // k, k, self.nq + 3))
        q[:, :, : self.nq] = Q.reshape(-1, k, self.nq)
        return [jacobians(model, data, qc.reshape(-1)).reshape(shape) for qc in q]


def _pinocchio() -> Any:
    """The ``pinocchio`` module, imported when first needed (``import dqlqr`` stays light)."""
    import pinocchio

    return pinocchio


_F8 = np.dtype(np.float64)


#: ``(1/2) t r = (t_a r_b) @ _TR`` with ``t_a r_b`` flattened (12,): the dual part of a pose.
_TR = np.stack(
    [
        0.5 * dq.qmul(np.concatenate([[0.0], np.eye(3)[a]]), np.eye(4)[b])
        for a in range(3)
        for b in range(4)
    ]
)
_TR.setflags(write=False)


#: ``h = [q, t (x) q] @ _POSE`` for Pinocchio's quaternion ``q = (qx, qy, qz, qw)`` and the
#: translation ``t`` (``SE3ToXYZQUAT``'s order): ``h = r + eps (1/2) t r`` with ``r = (qw, qx,
#: qy, qz)``, linear in ``q`` and bilinear in ``(t, q)``.
_POSE = np.zeros((16, 8))
_POSE[:4, :4] = np.eye(4)[[3, 0, 1, 2]].T  # r = (qw, qx, qy, qz)
_POSE[4:, 4:] = _TR.reshape(3, 4, 4)[:, [1, 2, 3, 0]].reshape(12, 4)
_POSE.setflags(write=False)

_Link = tuple[float, float, float, float, float, float, float, float, int, bool]


def _chain_product(
    links: tuple[_Link, ...], tool: tuple[float, float, float, float], ql: list[float]
) -> tuple[float, float, float, float]:
    """The chain quaternion ``prod_i F_i (cos(q_i/2) + sin(q_i/2) a_i) T`` of a revolute chain.

    In plain floats, with each quaternion ``w + x i + y j + z k`` held as the complex pair
    ``(w + x i, y + z i)``: the product is then ``(a1 b1 - a2 conj(b2), a1 b2 + a2 conj(b1))``
    (Cayley-Dickson), four complex products instead of sixteen real ones.
    """
    cos, sin, atan2 = math.cos, math.sin, math.atan2
    r1, r2 = 1.0 + 0.0j, 0.0j
    for f0, f1, f2, f3, a0, a1, a2, a3, i, unbounded in links:
        half = 0.5 * (atan2(ql[i + 1], ql[i]) if unbounded else ql[i])
        c, s = cos(half), sin(half)
        g1 = complex(c * f0 + s * a0, c * f1 + s * a1)
        g2 = complex(c * f2 + s * a2, c * f3 + s * a3)
        r1, r2 = r1 * g1 - r2 * g2.conjugate(), r1 * g2 + r2 * g1.conjugate()
    t1, t2 = complex(tool[0], tool[1]), complex(tool[2], tool[3])
    r1, r2 = r1 * t1 - r2 * t2.conjugate(), r1 * t2 + r2 * t1.conjugate()
    return (r1.real, r1.imag, r2.real, r2.imag)


def _signed_pose(
    xyzquat: list[float], s: tuple[float, float, float, float] | list[float]
) -> tuple[float, float, float, float, float, float, float, float]:
    """``h = r + eps (1/2) t r`` from ``SE3ToXYZQUAT`` (``x y z qx qy qz qw``), with the
    rotation quaternion ``r`` on the side of ``s``."""
    x, y, z, b, c, d, a = xyzquat
    if a * s[0] + b * s[1] + c * s[2] + d * s[3] < 0.0:
        a, b, c, d = -a, -b, -c, -d
    return (
        a,
        b,
        c,
        d,
        0.5 * (-x * b - y * c - z * d),
        0.5 * (x * a + y * d - z * c),
        0.5 * (-x * d + y * a + z * b),
        0.5 * (x * c - y * b + z * a),
    )


def _joint_kind(short: str, axis: Array) -> tuple[int, tuple[float, float, float]]:
    unit = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return _REVOLUTE, unit[short[-1]]
    if short == "JointModelRevoluteUnaligned":
        a = axis.ravel() / np.linalg.norm(axis)
        return _REVOLUTE, (float(a[0]), float(a[1]), float(a[2]))
    if short in ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ"):
        return _UNBOUNDED, unit[short[-1]]
    if short == "JointModelRevoluteUnboundedUnaligned":
        a = axis.ravel() / np.linalg.norm(axis)
        return _UNBOUNDED, (float(a[0]), float(a[1]), float(a[2]))
    if short in ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"):
        return _FIXED, (0.0, 0.0, 1.0)
    return _OTHER, (0.0, 0.0, 1.0)


def _rpy_quat(rpy: Sequence[float]) -> tuple[float, float, float, float]:
    """``qz(y) qy(p) qx(r)`` with half angles: the URDF's ``Rz(y) Ry(p) Rx(r)`` as a quaternion."""
    r, p, y = (0.5 * float(a) for a in rpy)
    qx = (math.cos(r), math.sin(r), 0.0, 0.0)
    qy = (math.cos(p), 0.0, math.sin(p), 0.0)
    qz = (math.cos(y), 0.0, 0.0, math.sin(y))
    return _qmul_t(_qmul_t(qz, qy), qx)


def _urdf_chain(path: Path, frame: str, model: Any) -> list[_ChainLink] | None:
    """The URDF joints from the root link to ``frame`` (a link or joint name), or ``None``."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return None
    by_child = {}
    by_name = {}
    for j in root.findall("joint"):  # not iter(): <transmission> has <joint> too
        child = j.find("child")
        if child is None:
            return None
        by_child[child.get("link")] = j
        by_name[j.get("name")] = j
    link = by_name[frame].find("child").get("link") if frame in by_name else frame  # type: ignore[union-attr]
    joints = []
    while link in by_child:
        j = by_child[link]
        joints.append(j)
        parent = j.find("parent")
        link = parent.get("link") if parent is not None else None
    chain: list[_ChainLink] = []
    for j in reversed(joints):
        origin = j.find("origin")
        rpy = [
            float(v)
            for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()
        ]
        name = j.get("name") or ""
        jtype = j.get("type")
        if jtype == "fixed" or not model.existJointName(name):
            # fixed, or locked in a reduced model (at its neutral position, where it adds no turn)
            chain.append(_ChainLink(0, _rpy_quat(rpy), _FIXED, 0))
            continue
        jid = int(model.getJointId(name))
        jm = model.joints[jid]
        kind, axis = _joint_kind(jm.shortname(), np.asarray(getattr(jm, "axis", [0, 0, 1])))
        if kind in (_REVOLUTE, _UNBOUNDED):
            ax_el = j.find("axis")
            if ax_el is not None:
                a = np.array([float(v) for v in ax_el.get("xyz", "1 0 0").split()])
                a = a / np.linalg.norm(a)
                axis = (float(a[0]), float(a[1]), float(a[2]))
        chain.append(_ChainLink(jid, _rpy_quat(rpy), kind, int(jm.idx_q), axis))
    return chain


def _quat_tuple(R: ArrayLike) -> tuple[float, float, float, float]:
    q = dq.quat_from_matrix(np.asarray(R, dtype=float))
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _qmul_t(
    a: tuple[float, float, float, float], b: tuple[float, float, float, float]
) -> tuple[float, float, float, float]:
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) and abs(x) < 1e10 else None


#: How far from 1 the norm of a continuous joint's ``(cos, sin)`` pair may be (then normalised).
UNIT_PAIR_TOLERANCE = 1e-6


def _check_vector(
    v: ArrayLike, n: int, name: str, robot: str | None = None, angles: int | None = None
) -> Array:
    where = f" for robot {robot!r}" if robot else ""
    # an arm with continuous joints also takes its `angles` joint angles
    alt = f" (or {angles} joint angles)" if angles is not None and angles != n else ""
    try:
        arr = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError.about(name, f"expected {n} numbers{alt}{where}, got {v!r}") from exc
    if arr.shape != (n,):
        raise InputError.about(
            name, f"expected a vector of length {n}{alt}{where}, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = [i for i, x in enumerate(arr) if not math.isfinite(x)]
        raise InputError.about(name, f"entries {bad} are not finite (NaN or infinity){where}")
    return arr
