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
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]

#: Obstacle kinds, as the scenario's ``[[obstacles]] kind`` names them.
KINDS: tuple[str, ...] = ("plane", "sphere")

#: The keys of one ``[[obstacles]]`` table, for every kind, and those of each kind.
COMMON_KEYS: tuple[str, ...] = ("name", "kind", "margin", "gain", "frames", "radii", "avoid")
KIND_KEYS: dict[str, tuple[str, ...]] = {
    "plane": ("point", "normal"),
    "sphere": ("center", "radius"),
}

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
    """An obstacle of ``kind`` (``"plane"`` or ``"sphere"``) from its fields."""
    classes: dict[str, type[Obstacle]] = {"plane": Plane, "sphere": Sphere}
    if kind not in classes:
        raise InputError.about("kind", f'expected "plane" or "sphere", got {kind!r}')
    return classes[kind](**fields)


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
    obstacles are not well made for ``robot`` (:func:`check_obstacles`), or (key ``"q0"``) if
    an arm sphere of an avoided obstacle starts closer than its margin."""
    check_obstacles(robot, obstacles)
    for obs in obstacles:
        if not obs.avoid:
            continue
        frames = obs.frames or (robot.frame,)
        d = obs.distance(frame_points(robot, q0, frames), obs.radii or (0.0,) * len(frames))
        i = int(np.argmin(d))
        if d[i] < obs.margin:
            where = (
                f"{-d[i]:.4g} m inside obstacle {obs.name!r}"
                if d[i] < 0
                else f"{d[i]:.4g} m from obstacle {obs.name!r}"
            )
            raise InputError.about(
                "q0",
                f"the arm starts {where} (frame {frames[i]!r}), closer than its margin "
                f"{obs.margin:g} m; start farther away, or lower the margin",
                value=float(d[i]),
                obstacle=obs.name,
            )
