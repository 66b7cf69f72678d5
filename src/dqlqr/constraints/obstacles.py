r"""Obstacles: planes and spheres in the world, and the arm's spheres that keep away from them.

An obstacle is plain data (its shape, a ``margin`` to keep, the vector-field ``gain`` eta, and
the arm's spheres: frame origins with radii) with a signed distance of world points. The signed
distance between the obstacle's surface and an arm sphere of centre ``p`` and radius ``rho`` is

.. math::

    d_{plane}(p) = n^T (p - p_0) - \rho, \qquad
    d_{sphere}(p) = \lVert p - c \rVert - R - \rho,

positive on the free side (``n`` the plane's unit normal, pointing to the free side, ``p_0`` a
point of the plane; ``c``, ``R`` the obstacle sphere's centre and radius). Its gradient in ``p``
is ``n``, resp. ``(p - c) / ||p - c||``; times the point's translational Jacobian it gives the
``J_d`` of the vector-field inequality ``-J_d qdot <= eta (d - margin)``
(:mod:`dqlqr.constraints.rows`; Marinho, Adorno et al., IEEE T-RO 2019).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]

#: Obstacle kinds, as the scenario's ``[[obstacles]] kind`` names them.
KINDS: tuple[str, ...] = ("plane", "sphere", "box", "capsule", "cylinder", "mesh")

#: The keys of one ``[[obstacles]]`` table, for every kind, and those of each kind.
COMMON_KEYS: tuple[str, ...] = ("name", "kind", "margin", "gain", "frames", "radii", "avoid")
KIND_KEYS: dict[str, tuple[str, ...]] = {
    "plane": ("point", "normal"),
    "sphere": ("center", "radius"),
    "box": ("center", "size", "orientation", "arm"),
    "capsule": ("center", "axis", "radius", "length", "arm"),
    "cylinder": ("center", "axis", "radius", "length", "arm"),
    "mesh": ("path", "center", "orientation", "scale", "arm"),
}
#: The keys each kind needs (the others have defaults).
REQUIRED_KEYS: dict[str, tuple[str, ...]] = {
    "plane": ("point", "normal"),
    "sphere": ("center", "radius"),
    "box": ("center", "size"),
    "capsule": ("center", "axis", "radius", "length"),
    "cylinder": ("center", "axis", "radius", "length"),
    "mesh": ("path",),
}
#: What a shape obstacle keeps away from: the arm's collision model or spheres on frames.
ARMS: tuple[str, ...] = ("collision", "frames")

#: The vector-field gain eta (1/s) when none is given: DQ Robotics' examples use 10 at 1 ms.
DEFAULT_GAIN = 10.0


def _vector3(value: ArrayLike, key: str) -> Array:
    v = np.array(value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError.about(key, f"expected 3 finite numbers (m), got {np.asarray(value)!r}")
    return v


@dataclass(frozen=True, kw_only=True, eq=False)
class Obstacle:
    """What every obstacle has (see :class:`Plane`, :class:`Sphere`).

    Attributes
    ----------
    name
        For messages and reports.
    margin
        The distance to keep (m, ``>= 0``) between the obstacle's surface and each arm sphere's.
    gain
        eta (1/s, ``> 0``): how fast an arm sphere may approach the margin,
        ``d' >= -eta (d - margin)``.
    frames, radii
        The arm's spheres: the origins of these frames of the robot's model, with these radii
        (m, ``>= 0``); an empty ``frames`` means the robot's tool frame, radius 0.
    avoid
        False: the obstacle is only in the world (drawn, its distances reported), not a
        constraint.
    """

    kind: ClassVar[str] = ""
    name: str
    margin: float = 0.0
    gain: float = DEFAULT_GAIN
    frames: tuple[str, ...] = ()
    radii: tuple[float, ...] = ()
    avoid: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise InputError.about("margin", f"expected a number >= 0 (m), got {self.margin!r}")
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise InputError.about("gain", f"expected a number > 0 (1/s), got {self.gain!r}")
        object.__setattr__(self, "frames", tuple(str(f) for f in self.frames))
        radii = tuple(float(r) for r in self.radii) if self.radii else (0.0,) * len(self.frames)
        if len(radii) != max(len(self.frames), 1 if radii else 0):
            raise InputError.about(
                "radii",
                f"expected one radius per frame ({len(self.frames)}), got {len(radii)}",
            )
        if any(not (np.isfinite(r) and r >= 0) for r in radii):
            raise InputError.about("radii", f"expected numbers >= 0 (m), got {list(radii)}")
        object.__setattr__(self, "radii", radii)

    def surface_distance(self, points: ArrayLike) -> Array:
        """Signed distance (m) from the obstacle's surface to world points ``(..., 3)``."""
        raise NotImplementedError

    def gradient(self, points: ArrayLike) -> Array:
        """The unit gradient ``(..., 3)`` of :meth:`surface_distance` at world points."""
        raise NotImplementedError

    def distance(self, points: ArrayLike, radii: ArrayLike | None = None) -> Array:
        """Signed distance (m) between the obstacle's surface and spheres of centres ``points
        (..., 3)`` and ``radii`` (default: this obstacle's :attr:`radii`, one per point)."""
        r = np.asarray(self.radii if radii is None else radii, dtype=np.float64)
        return self.surface_distance(points) - r

    def describe(self) -> dict[str, Any]:
        """JSON-able: kind, name, shape, margin, gain, frames, radii, avoid."""
        return {
            "kind": self.kind,
            "name": self.name,
            **self._shape(),
            "margin": self.margin,
            "gain": self.gain,
            "frames": list(self.frames),
            "radii": list(self.radii),
            "avoid": self.avoid,
        }

    def _shape(self) -> dict[str, Any]:
        raise NotImplementedError

    def closest(self, robot: Any, q: ArrayLike) -> tuple[float, str]:
        """The smallest distance at ``q`` (m) between the obstacle and what keeps away from
        it, and where (a frame, or a pair ``"link_a/link_b"``)."""
        frames = self.frames or (robot.frame,)
        d = self.distance(frame_points(robot, q, frames), self.radii or (0.0,) * len(frames))
        i = int(np.argmin(d))
        return float(d[i]), frames[i]

    def with_frames(self, frames: tuple[str, ...], radii: tuple[float, ...]) -> Obstacle:
        """A copy on other arm spheres (the scenario resolves the default tool frame)."""
        from dataclasses import replace

        return replace(self, frames=frames, radii=radii)


@dataclass(frozen=True, kw_only=True, eq=False)
class Plane(Obstacle):
    """A half-space: the plane through ``point`` with the normal ``normal`` (towards the free
    side, normalised here), ``d(p) = n^T (p - point)``."""

    kind: ClassVar[str] = "plane"
    point: Array = field(default_factory=lambda: np.zeros(3))
    normal: Array = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        super().__post_init__()
        point = _vector3(self.point, "point")
        normal = _vector3(self.normal, "normal")
        norm = float(np.linalg.norm(normal))
        if not norm > 1e-12:
            raise InputError.about("normal", f"expected a nonzero vector, got {normal.tolist()}")
        object.__setattr__(self, "point", point)
        object.__setattr__(self, "normal", normal / norm)

    def surface_distance(self, points: ArrayLike) -> Array:
        p = np.asarray(points, dtype=np.float64)
        return (p - self.point) @ self.normal

    def gradient(self, points: ArrayLike) -> Array:
        p = np.asarray(points, dtype=np.float64)
        return np.broadcast_to(self.normal, p.shape).copy()

    def _shape(self) -> dict[str, Any]:
        return {"point": self.point.tolist(), "normal": self.normal.tolist()}


@dataclass(frozen=True, kw_only=True, eq=False)
class Sphere(Obstacle):
    """A ball of centre ``center`` and radius ``radius`` (m, ``>= 0``),
    ``d(p) = ||p - center|| - radius``."""

    kind: ClassVar[str] = "sphere"
    center: Array = field(default_factory=lambda: np.zeros(3))
    radius: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "center", _vector3(self.center, "center"))
        if not (np.isfinite(self.radius) and self.radius >= 0):
            raise InputError.about("radius", f"expected a number >= 0 (m), got {self.radius!r}")
        object.__setattr__(self, "radius", float(self.radius))

    def surface_distance(self, points: ArrayLike) -> Array:
        p = np.asarray(points, dtype=np.float64)
        return np.linalg.norm(p - self.center, axis=-1) - self.radius

    def gradient(self, points: ArrayLike) -> Array:
        p = np.asarray(points, dtype=np.float64)
        v = p - self.center
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        # at the centre any direction is a gradient; take +z so that the row stays defined
        return np.where(n > 1e-12, v / np.where(n > 1e-12, n, 1.0), np.array([0.0, 0.0, 1.0]))

    def _shape(self) -> dict[str, Any]:
        return {"center": self.center.tolist(), "radius": self.radius}


def obstacle(kind: str, **fields: Any) -> Obstacle:
    """An obstacle of ``kind`` (one of :data:`KINDS`) from its fields."""
    classes: dict[str, type[Obstacle]] = {
        "plane": Plane,
        "sphere": Sphere,
        "box": Box,
        "capsule": Capsule,
        "cylinder": Cylinder,
        "mesh": Mesh,
    }
    if kind not in classes:
        raise InputError.about("kind", f"expected one of {', '.join(KINDS)}, got {kind!r}")
    return classes[kind](**fields)


def rotation(orientation: ArrayLike | None, key: str = "orientation") -> Array:
    """The rotation matrix of a quaternion ``[w, x, y, z]`` (normalised here) or of roll,
    pitch, yaw ``[r, p, y]`` (rad, ``R = Rz(y) Ry(p) Rx(r)``); the identity for None."""
    if orientation is None:
        return np.eye(3)
    v = np.array(orientation, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(v)) or v.shape not in ((3,), (4,)):
        raise InputError.about(
            key,
            f"expected a quaternion [w, x, y, z] or roll, pitch, yaw [r, p, y], got {v.tolist()}",
        )
    import pinocchio as pin

    if v.shape == (3,):
        return np.array(pin.rpy.rpyToMatrix(*v.tolist()))
    n = float(np.linalg.norm(v))
    if not n > 1e-12:
        raise InputError.about(key, f"expected a nonzero quaternion, got {v.tolist()}")
    w, x, y, z = (v / n).tolist()
    return np.array(pin.Quaternion(w, x, y, z).toRotationMatrix())


def z_to(axis: Array) -> Array:
    """A rotation matrix taking the z axis onto the unit vector ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(z, axis), float(z @ axis)
    if c < -1.0 + 1e-12:  # opposite: a half turn about x
        return np.diag([1.0, -1.0, -1.0])
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


@dataclass(frozen=True, kw_only=True, eq=False)
class Geometric(Obstacle):
    """An obstacle whose distances coal computes between convex geometries
    (:mod:`dqlqr.constraints.collision`): the arm's self-collision, and the shapes.

    Attributes
    ----------
    detection
        The distance (m, ``>= margin``) under which a pair gets its row and coal's distance;
        beyond it the broad phase's bound stands for it.
    arm_model
        The arm's :class:`~dqlqr.constraints.collision.ArmGeometry` (shared by every obstacle
        of a scenario), or None: made from the robot when needed.
    """

    detection: float = 0.05
    arm_model: Any = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.detection) and self.detection >= self.margin):
            raise InputError.about(
                "detection",
                f"expected a distance >= the margin {self.margin:g} m, got {self.detection!r}",
                value=self.detection,
            )

    @property
    def needs_arm(self) -> bool:
        """Whether its pairs are with the arm's collision model."""
        return True

    def geometry_pairs(self, robot: Any, arm: Any) -> list[tuple[Any, Any, str, float]]:
        """Per pair ``((key, (name, joint, placement, coal geometry)) x 2, label, radius)``:
        the geometries of :class:`~dqlqr.constraints.collision.GeometryRows` (a key names a
        geometry shared by several pairs)."""
        raise NotImplementedError

    def closest(self, robot: Any, q: ArrayLike) -> tuple[float, str]:
        from dqlqr.constraints.collision import GeometryRows

        rows = GeometryRows(robot, (self,), [0])
        d = rows.distances(np.asarray(q, dtype=np.float64), exact=True)
        if not d:
            return math.inf, ""
        i = int(np.argmin(d))
        return d[i], rows.pairs[i][1]

    def surface_distance(self, points: ArrayLike) -> Array:
        """coal's distance from the shape to world points (spheres of radius 0)."""
        import coal

        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        g, T = self.shape()
        req, dot = coal.DistanceRequest(), coal.Sphere(0.0)
        out = []
        for x in p:
            res = coal.DistanceResult()
            out.append(coal.distance(g, T, dot, coal.Transform3s(np.eye(3), x), req, res))
        return np.array(out).reshape(np.shape(points)[:-1])

    def shape(self) -> tuple[Any, Any]:
        """The coal geometry and its placement in the world (``coal.Transform3s``)."""
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True, eq=False)
class SelfCollision(Geometric):
    """The arm's own links as obstacles of each other (``[collisions]``): the pairs of
    :class:`~dqlqr.constraints.collision.ArmGeometry`, ``srdf`` the file its disabled pairs
    come from (None: example-robot-data's for a built-in, else the no-SRDF rule)."""

    kind: ClassVar[str] = "self"
    srdf: str | None = None

    def geometry_pairs(self, robot: Any, arm: Any) -> list[tuple[Any, Any, str, float]]:
        obj = arm.objects
        return [
            (
                (("arm", a), obj[a][0:1] + obj[a][2:]),
                (("arm", b), obj[b][0:1] + obj[b][2:]),
                arm.label(a, b),
                0.0,
            )
            for a, b in arm.pairs
        ]

    def _shape(self) -> dict[str, Any]:
        arm = self.arm_model
        return {
            "detection": self.detection,
            "srdf": None if arm is None or arm.srdf is None else str(arm.srdf),
            "n_pairs": None if arm is None else len(arm.pairs),
        }


@dataclass(frozen=True, kw_only=True, eq=False)
class Shape(Geometric):
    """A convex shape in the world, placed by ``center`` and ``orientation`` (a quaternion
    ``[w, x, y, z]`` or roll, pitch, yaw), kept against the arm's collision model (``arm =
    "collision"``) or against the spheres of ``frames``/``radii`` (``arm = "frames"``)."""

    center: Array = field(default_factory=lambda: np.zeros(3))
    orientation: Any = None
    arm: str = "frames"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "center", _vector3(self.center, "center"))
        if self.arm not in ARMS:
            raise InputError.about("arm", f'expected "collision" or "frames", got {self.arm!r}')
        object.__setattr__(self, "_rotation", rotation(self.orientation))

    @property
    def needs_arm(self) -> bool:
        return self.arm == "collision"

    def shape(self) -> tuple[Any, Any]:
        import coal

        return self.geometry(), coal.Transform3s(self.rotation_matrix, self.center)

    @property
    def rotation_matrix(self) -> Array:
        return self._rotation  # type: ignore[attr-defined]

    def geometry(self) -> Any:
        """The coal geometry in the shape's own frame."""
        raise NotImplementedError

    def geometry_pairs(self, robot: Any, arm: Any) -> list[tuple[Any, Any, str, float]]:
        import coal
        import pinocchio as pin

        me = (
            ("obstacle", id(self)),  # two obstacles of one name stay two
            (self.name, 0, pin.SE3(self.rotation_matrix, self.center), self.geometry()),
        )
        if self.arm == "collision":
            return [
                (me, (("arm", g), (o[0], o[2], o[3], o[4])), o[1], 0.0)
                for g, o in enumerate(arm.objects)
            ]
        model = robot.model
        out = []
        for f, r in zip(self.frames or (robot.frame,), self.radii or (0.0,), strict=True):
            frame = model.frames[model.getFrameId(f)]
            sphere = (
                f"{f} sphere {r:g}",
                int(frame.parentJoint),
                pin.SE3(frame.placement),
                coal.Sphere(r),
            )
            out.append((me, (("frame", f, r), sphere), f, r))
        return out

    def _shape(self) -> dict[str, Any]:
        return {
            "center": self.center.tolist(),
            "rotation": self.rotation_matrix.tolist(),
            "arm": self.arm,
            "detection": self.detection,
            **self._size(),
        }

    def _size(self) -> dict[str, Any]:
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True, eq=False)
class Box(Shape):
    """A box of full side lengths ``size`` (m) about its centre."""

    kind: ClassVar[str] = "box"
    size: Array = field(default_factory=lambda: np.ones(3))

    def __post_init__(self) -> None:
        super().__post_init__()
        size = _vector3(self.size, "size")
        if np.any(size <= 0):
            raise InputError.about("size", f"expected 3 side lengths > 0 (m), got {size.tolist()}")
        object.__setattr__(self, "size", size)

    def geometry(self) -> Any:
        import coal

        return coal.Box(*self.size.tolist())

    def _size(self) -> dict[str, Any]:
        return {"size": self.size.tolist()}


@dataclass(frozen=True, kw_only=True, eq=False)
class Capsule(Shape):
    """A capsule: the segment of ``length`` (m) along ``axis`` through ``center``, swept by a
    ball of ``radius``."""

    kind: ClassVar[str] = "capsule"
    axis: Array = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    radius: float = 0.0
    length: float = 0.0

    def __post_init__(self) -> None:
        axis = _vector3(self.axis, "axis")
        norm = float(np.linalg.norm(axis))
        if not norm > 1e-12:
            raise InputError.about("axis", f"expected a nonzero vector, got {axis.tolist()}")
        object.__setattr__(self, "axis", axis / norm)
        object.__setattr__(self, "orientation", None)
        super().__post_init__()
        object.__setattr__(self, "_rotation", z_to(self.axis))
        for key in ("radius", "length"):
            v = getattr(self, key)
            if not (np.isfinite(v) and v > 0):
                raise InputError.about(key, f"expected a number > 0 (m), got {v!r}")
            object.__setattr__(self, key, float(v))

    def geometry(self) -> Any:
        import coal

        return coal.Capsule(self.radius, self.length)

    def _size(self) -> dict[str, Any]:
        return {"axis": self.axis.tolist(), "radius": self.radius, "length": self.length}


@dataclass(frozen=True, kw_only=True, eq=False)
class Cylinder(Capsule):
    """A solid cylinder of ``radius`` and ``length`` (m) along ``axis`` about ``center``."""

    kind: ClassVar[str] = "cylinder"

    def geometry(self) -> Any:
        import coal

        return coal.Cylinder(self.radius, self.length)


@dataclass(frozen=True, kw_only=True, eq=False)
class Mesh(Shape):
    """The convex hull of an STL/OBJ mesh file ``path`` (its coordinates times ``scale``),
    its origin placed at ``center`` with ``orientation``."""

    kind: ClassVar[str] = "mesh"
    path: str = ""
    scale: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError.about("scale", f"expected a number > 0, got {self.scale!r}")
        import coal

        p = Path(self.path)
        if not p.is_file():
            raise InputError.about("path", f"{p}: no such mesh file", value=str(p))
        try:
            bvh = coal.MeshLoader().load(str(p), np.full(3, float(self.scale)))
            bvh.buildConvexHull(True, "Qt")
            hull = bvh.convex
        except (RuntimeError, ValueError) as exc:
            # coal's (assimp's) message: where in its C++, then "message: ..." and details
            lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
            start = next((i for i, x in enumerate(lines) if x.startswith("message:")), None)
            said = lines[start:] if start is not None else lines[-1:]
            why = "; ".join(x.removeprefix("message:").strip() for x in said if "Hint" not in x)
            raise InputError.about(
                "path", f"{p}: coal cannot load this mesh (STL or OBJ expected): {why}"
            ) from None
        if hull is None or hull.num_points < 4:
            raise InputError.about("path", f"{p}: the mesh has no volume (fewer than 4 points)")
        object.__setattr__(self, "_hull", hull)

    def geometry(self) -> Any:
        return self._hull  # type: ignore[attr-defined]

    def _size(self) -> dict[str, Any]:
        return {"path": str(self.path), "scale": self.scale}


def frame_points(robot: Any, q: ArrayLike, frames: tuple[str, ...]) -> Array:
    """World positions ``(len(frames), 3)`` of the origins of ``frames`` at ``q`` (Pinocchio,
    on a data of its own: the robot's is left as it was)."""
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=np.float64))
    return np.array([data.oMf[model.getFrameId(f)].translation for f in frames]).reshape(-1, 3)


def check_obstacles(robot: Any, obstacles: tuple[Obstacle, ...] | list[Obstacle]) -> None:
    """Raise :class:`InputError` (naming the obstacle in its field ``obstacle``) unless the
    obstacles can be told apart and each arm sphere is on a frame a joint of ``robot`` moves:

    - two obstacles of one name (key ``"name"``): reports, messages and the sweep's
      ``min_distance[<name>]`` columns name them;
    - a frame the model lacks, one named twice in an obstacle, or one fixed to the base (key
      ``"frames"``): no joint moves a fixed frame, so its distance never changes and its row
      could never be met by moving.
    """
    seen: set[str] = set()
    names = [str(f.name) for f in robot.model.frames]
    for obs in obstacles:
        if obs.name in seen:
            raise InputError.about(
                "name",
                f"two obstacles are named {obs.name!r}; expected a name of its own for each "
                "(reports and messages name them)",
                value=obs.name,
                obstacle=obs.name,
            )
        seen.add(obs.name)
        twice = sorted({f for f in obs.frames if obs.frames.count(f) > 1})
        if twice:
            raise InputError.about(
                "frames",
                f"{twice[0]!r} is named twice; expected each frame once (one sphere per frame)",
                value=list(obs.frames),
                obstacle=obs.name,
            )
        for f in obs.frames:
            if f not in names:
                close = difflib.get_close_matches(f, names, n=1, cutoff=0.5)
                raise InputError.about(
                    "frames",
                    f"robot {robot.name!r} has no frame {f!r}"
                    + (f'; did you mean "{close[0]}"?' if close else ""),
                    value=f,
                    obstacle=obs.name,
                )
            if int(robot.model.frames[robot.model.getFrameId(f)].parentJoint) == 0:
                moved = [
                    str(x.name)
                    for x in robot.model.frames
                    if int(x.parentJoint) > 0 and str(x.type).endswith(("BODY", "OP_FRAME"))
                ]
                raise InputError.about(
                    "frames",
                    f"frame {f!r} of robot {robot.name!r} is fixed to the base: no joint moves "
                    "it, so its distance to the obstacle never changes; expected frames on the "
                    f"arm, e.g. {', '.join(moved[-3:])}",
                    value=f,
                    obstacle=obs.name,
                )


def check_start(
    robot: Any, q0: ArrayLike, obstacles: tuple[Obstacle, ...] | list[Obstacle]
) -> None:
    """Raise :class:`InputError` (naming the obstacle in its field ``obstacle``) if the
    obstacles are not well made for ``robot`` (:func:`check_obstacles`), or (key ``"q0"``,
    naming the closest frame or pair) if an avoided obstacle starts closer than its margin."""
    check_obstacles(robot, obstacles)
    for obs in obstacles:
        if not obs.avoid:
            continue
        d, where = obs.closest(robot, q0)
        if d < obs.margin:
            what = (
                "pair"
                if obs.kind == "self"
                else "link"
                if getattr(obs, "arm", "frames") == "collision"
                else "frame"
            )
            how = f"{-d:.4g} m inside" if d < 0 else f"{d:.4g} m from"
            raise InputError.about(
                "q0",
                f"the arm starts {how} obstacle {obs.name!r} ({what} {where!r}), closer than "
                f"its margin {obs.margin:g} m; start farther away, or lower the margin",
                value=float(d),
                obstacle=obs.name,
                pair=where,
            )
