r"""The arm's collision model and the rows that keep pairs of geometries apart (issue 31).

**The arm's geometry** (:class:`ArmGeometry`) is Pinocchio's ``GeometryModel`` of the URDF's
``<collision>`` elements, each mesh replaced by its convex hull (coal's
``buildConvexHull(True, "Qt")``), primitives (boxes, cylinders, spheres) kept. Its
**self-collision pairs** are every pair of geometries on links that move relative to each
other (geometries fixed to one joint never change their distance), minus the SRDF's
``disable_collisions`` (example-robot-data's SRDF for a built-in arm that has one, or
``[collisions] srdf``). Without an SRDF the pairs of adjacent links (one joint apart) are left
out, and so are the pairs already in contact at the robot's home pose, with a warning naming
them.

**The rows** (:class:`GeometryRows`). For a pair ``(A, B)`` of convex geometries coal gives the
distance ``d`` (negative: the penetration depth), the witness points ``p_A``, ``p_B`` and the
unit normal ``n`` from ``A`` to ``B``. Then, with ``J_X(p)`` the translational Jacobian of the
point ``p`` fixed to the body of ``X`` (Pinocchio's joint Jacobian in the world frame, ``J_lin
+ [p]_x^T J_ang``, i.e. ``n^T J_X(p) = n^T J_lin + (p \times n)^T J_ang``),

.. math::

    \dot d = n^T (J_B(p_B) - J_A(p_A)) \dot q = J_d \dot q, \qquad
    -J_d \dot q \le \eta (d - d_{margin}),

the vector-field inequality of the other obstacles (:mod:`dqlqr.constraints.rows`). A shape
obstacle (:class:`~dqlqr.constraints.obstacles.Box`, ...) is a geometry of the world
(``J_A = 0``) paired with every arm geometry (``arm = "collision"``) or with spheres on frames
(``arm = "frames"``).

**Broad phase.** Each geometry has a bounding sphere (centre and radius of coal's local AABB),
carried by the geometry's placement; ``|c_A - c_B| - rho_A - rho_B`` is a lower bound of the
pair's distance. In a closed loop's run (``run``) the last evaluation bounds it too: ``d(q) >=
d(q') - R |q - q'|_1``, ``R`` the pair's speed bound (:meth:`GeometryRows.bounds`); near
contact the spheres of the Panda's long links keep about 28 of its 44 pairs, this bound about
15 (11 within detection). A pair whose bound is at least ``detection`` gets no narrow phase and
a row that always holds (``0 <= eta (d_lb - margin)``); only the pairs that may be within
``detection`` go to coal (one ``computeDistance`` each: reading a result back from one call on
every pair costs about as much as computing it), and only those coal finds within it get a row
of its witness points (the others' rows are ``0 <= eta (d - margin)``, as mink's and placo's
detection distance).
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]

#: ``[collisions]`` defaults: the margin (m), the distance under which a pair gets a row (m).
DEFAULT_MARGIN = 0.01
DEFAULT_DETECTION = 0.05
#: coal's GJK tolerance (its default is 1e-6): at 1e-6 its distances move by up to about 3e-7
#: m between nearby configurations, which shows as 4% in a finite difference of 1e-5 rad; at
#: 1e-9 the rows match the differences to 1e-7, at 6% more time.
GJK_TOLERANCE = 1e-9
#: How far (m) a run's pairs may have come closer since its last evaluation, by the speed
#: bound, for :meth:`GeometryRows.rows_into`'s broad phase to bound them from that one alone.
LAZY_SLACK = 0.02


#: The Levi-Civita symbol: ``(a x b)_i = eps_ijk a_j b_k``.
_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_ZERO, _ONE, _EYE = np.zeros(1), np.ones(1), np.eye(4)  # _EYE: the world's placement
#: ``p x n = vec(p n') E``: the cross product as one matrix product of the outer product
#: (``vec(p n')_{3j+k} = p_j n_k``), so ``(p x n)' J_ang = vec(p n') (E J_ang)``.
_CROSS = _LEVI_CIVITA.transpose(1, 2, 0).reshape(9, 3)


def _carry(M: Array, V: Array, carriers: NDArray[np.intp]) -> Array:
    """``M[carriers[i]] V[i]`` for every vector ``i`` (``M (c, 3, 4)`` affine maps, ``V (...,
    4)`` homogeneous vectors, ``carriers`` of ``V``'s leading shape), in one ``matmul``."""
    return np.matmul(M[carriers], V[..., None])[..., 0]


class CollisionWarning(UserWarning):
    """A pair left out of the self-collision pairs without an SRDF saying so."""


def chain_reach(model: Any, joint_id: int, tail: float) -> list[float]:
    """Per velocity index, a bound on the speed of any point within ``tail`` (m) of the origin
    of joint ``joint_id`` per unit speed of that joint (0 for joints that do not carry it).

    A revolute joint moves the point at ``|axis x (p - o_j)| <= |p - o_j|`` per rad/s, and
    ``|p - o_j|`` is at most ``tail`` plus the lengths of the joint placements from the joint
    to ``joint_id`` while every joint in between is revolute; a prismatic joint moves it at 1
    per m/s. Past any other joint (or a prismatic one, whose length varies) the bound is
    infinite."""
    chain = [int(j) for j in model.supports[int(joint_id)]][1:]
    out = [0.0] * model.nv
    rigid = True  # every joint between this one and the point is revolute
    for j in reversed(chain):
        joint = model.joints[j]
        short = joint.shortname()
        revolute = joint.nv == 1 and short.startswith("JointModelR")
        prismatic = joint.nv == 1 and short.startswith("JointModelP")
        for iv in range(joint.idx_v, joint.idx_v + joint.nv):
            out[iv] = 1.0 if prismatic else (tail if revolute and rigid else math.inf)
        rigid = rigid and revolute
        tail += float(np.linalg.norm(model.jointPlacements[j].translation))
    return out


def _bounding_sphere(geometry: Any) -> tuple[Array, float]:
    """The centre (in the geometry's frame) and radius of coal's local AABB's sphere."""
    geometry.computeLocalAABB()
    return np.array(geometry.aabb_center, dtype=np.float64), float(geometry.aabb_radius)


def builtin_srdf(robot: Any) -> Path | None:
    """example-robot-data's SRDF of a built-in arm, if it ships one (the Panda, the UR5)."""
    if not getattr(robot, "builtin", False) or getattr(robot, "urdf_path", None) is None:
        return None
    from dqlqr.robot.model import BUILTINS

    spec = BUILTINS.get(robot.name)
    if spec is None or spec.erd_loader is None:
        return None
    from example_robot_data import robots_loader

    name = getattr(getattr(robots_loader, spec.erd_loader), "srdf_filename", "")
    if not name:
        return None
    path = Path(robot.urdf_path).parents[1] / "srdf" / name
    return path if path.is_file() else None


def read_srdf(path: Path, links: list[str]) -> list[tuple[str, str]]:
    """The ``disable_collisions`` link pairs of the SRDF ``path``.

    Raises
    ------
    InputError
        Key ``srdf``: the file does not exist or is not XML, or it names links the URDF lacks
        (listing them).
    """
    if not path.is_file():
        raise InputError.about("srdf", f"{path}: no such SRDF file", value=str(path))
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError.about("srdf", f"{path}: not an SRDF (XML) file: {exc}") from None
    pairs = [(e.get("link1", ""), e.get("link2", "")) for e in root.iter("disable_collisions")]
    unknown = sorted({x for p in pairs for x in p if x not in links})
    if unknown:
        raise InputError.about(
            "srdf",
            f"{path}: names links the robot does not have: {', '.join(unknown)}; its links "
            f"are {', '.join(links)}",
            value=unknown,
        )
    return pairs


class ArmGeometry:
    """The arm's collision geometries and self-collision pairs (module docstring).

    Attributes
    ----------
    objects
        Per geometry: ``(name, link, parent joint, placement in the joint's frame, coal
        geometry)``; meshes are their convex hulls.
    pairs
        The self-collision pairs, as indices into :attr:`objects`.
    srdf
        The SRDF whose pairs were disabled, or None (the no-SRDF rule).
    left_out
        Without an SRDF: the link pairs left out because they touch at the home pose.
    """

    def __init__(self, robot: Any, srdf: str | Path | None = None) -> None:
        import coal
        import pinocchio as pin

        base = getattr(robot, "collision_model", None)
        if base is None or int(base.ngeoms) == 0:
            why = getattr(robot, "visual_error", None) or "it has no <collision> elements"
            raise InputError.about(
                "collisions", f"robot {robot.name!r} has no collision model: {why}"
            )
        model = robot.model
        self.model = model
        self.objects: list[tuple[str, str, int, Any, Any]] = []
        for go in base.geometryObjects:
            geometry = go.geometry
            if isinstance(geometry, coal.BVHModelBase):
                geometry.buildConvexHull(True, "Qt")
                geometry = geometry.convex
            link = str(model.frames[go.parentFrame].name)
            self.objects.append(
                (str(go.name), link, int(go.parentJoint), pin.SE3(go.placement), geometry)
            )
        links = [str(f.name) for f in model.frames if f.type == pin.FrameType.BODY]
        path = Path(srdf) if srdf is not None else builtin_srdf(robot)
        self.srdf = path
        disabled = {frozenset(p) for p in read_srdf(path, links)} if path is not None else set()
        candidates = []
        for a in range(len(self.objects)):
            for b in range(a + 1, len(self.objects)):
                (_, la, ja, _, _), (_, lb, jb, _, _) = self.objects[a], self.objects[b]
                if ja == jb or frozenset((la, lb)) in disabled:
                    continue
                if path is None and (model.parents[ja] == jb or model.parents[jb] == ja):
                    continue
                candidates.append((a, b))
        self.left_out: list[tuple[str, str]] = []
        if path is None:
            home = getattr(robot, "home", None)
            q = np.asarray(home if home is not None else pin.neutral(model), dtype=np.float64)
            d = self.pair_distances(q, candidates)
            touching = [p for p, x in zip(candidates, d, strict=True) if x <= 0.0]
            self.left_out = sorted({(self.objects[a][1], self.objects[b][1]) for a, b in touching})
            names = ", ".join(f"{a}/{b}" for a, b in self.left_out) or "none"
            warnings.warn(
                f"robot {robot.name!r} has no SRDF: left out the adjacent links' pairs and those "
                f"in contact at its home pose ({names}); give [collisions] srdf to choose",
                CollisionWarning,
                stacklevel=2,
            )
            candidates = [p for p in candidates if p not in touching]
        self.pairs = candidates

    def label(self, a: int, b: int) -> str:
        """``"link_a/link_b"``: a pair as reports name it."""
        return f"{self.objects[a][1]}/{self.objects[b][1]}"

    def pair_distances(self, q: Array, pairs: list[tuple[int, int]] | None = None) -> list[float]:
        """coal's distance of each pair (default :attr:`pairs`) at ``q``, computed here directly
        (``coal.distance`` on the placed hulls): the ground truth the rows are judged by."""
        import coal
        import pinocchio as pin

        data = self.model.createData()
        pin.forwardKinematics(self.model, data, q)
        placed = [data.oMi[j] * placement for (_, _, j, placement, _) in self.objects]
        out = []
        req = coal.DistanceRequest()
        req.gjk_tolerance = GJK_TOLERANCE
        for a, b in self.pairs if pairs is None else pairs:
            res = coal.DistanceResult()
            Ta = coal.Transform3s(placed[a].rotation, placed[a].translation)
            Tb = coal.Transform3s(placed[b].rotation, placed[b].translation)
            out.append(
                float(coal.distance(self.objects[a][4], Ta, self.objects[b][4], Tb, req, res))
            )
        return out


class GeometryRows:
    """The distances and rows of the geometry pairs of some obstacles (module docstring).

    Parameters
    ----------
    robot
        The arm.
    obstacles
        The scenario's obstacles, all of them (the indices name them).
    indices
        Those of coal's obstacles (:class:`~dqlqr.constraints.obstacles.SelfCollision`, the
        shapes), whose ``geometry_pairs`` give the pairs here.

    Attributes
    ----------
    pairs
        Per pair ``(obstacle index, label, radius)``, as :class:`ObstacleRows` lists them.
    avoided
        The indices into :attr:`pairs` of the avoided pairs: the rows' order.
    """

    def __init__(self, robot: Any, obstacles: tuple[Any, ...], indices: list[int]) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model = robot.model
        self.data = self.model.createData()
        arm = next(
            (obstacles[i].arm_model for i in indices if obstacles[i].arm_model is not None), None
        )
        geom = pin.GeometryModel()
        self._geom_ids: dict[tuple[str, Any], int] = {}
        self.pairs: list[tuple[int, str, float]] = []
        pair_geoms: list[tuple[int, int]] = []
        params: list[tuple[float, float, float, bool]] = []  # gain, margin, detection, avoid

        def add(key: tuple[str, Any], name: str, joint: int, placement: Any, g: Any) -> int:
            if key not in self._geom_ids:
                go = pin.GeometryObject(name, joint, placement, g)
                self._geom_ids[key] = int(geom.addGeometryObject(go))
            return self._geom_ids[key]

        for i in indices:
            obs = obstacles[i]
            if arm is None and obs.needs_arm:
                arm = ArmGeometry(robot)  # the built-in's SRDF, or the no-SRDF rule
            for (ka, a), (kb, b), label, radius in obs.geometry_pairs(robot, arm):
                ia, ib = add(ka, *a), add(kb, *b)
                pair_geoms.append((ia, ib))
                self.pairs.append((i, label, radius))
                params.append((obs.gain, obs.margin, obs.detection, obs.avoid))
        for ia, ib in pair_geoms:
            geom.addCollisionPair(pin.CollisionPair(ia, ib))
        # Pinocchio orders each pair (first < second): coal's point 1 is on ``first``
        pair_geoms = [(int(p.first), int(p.second)) for p in geom.collisionPairs]
        assert len(pair_geoms) == len(self.pairs)
        self.geom = geom
        self.gdata = pin.GeometryData(geom)
        for request in self.gdata.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
        self.arm = arm
        self._pair_geoms = pair_geoms
        self._params = params
        spheres = [_bounding_sphere(go.geometry) for go in geom.geometryObjects]
        self._centres = [c for c, _ in spheres]
        self._radii = np.array([r for _, r in spheres])
        self._joints = [int(go.parentJoint) for go in geom.geometryObjects]
        # per geometry its speed bound per joint (chain_reach): any of its points is within
        # |placement * centre| + radius of its joint's origin
        reach = [
            np.array(
                chain_reach(self.model, j, float(np.linalg.norm(go.placement.act(c))) + r)
                if j > 0
                else [0.0] * self.model.nv
            )
            for go, j, (c, r) in zip(geom.geometryObjects, self._joints, spheres, strict=True)
        ]
        supports = [set(int(s) for s in self.model.supports[j]) for j in self._joints]
        self.avoided = np.array([k for k, p in enumerate(params) if p[3]], dtype=np.intp)
        # per pair R: |d(q) - d(q')| <= R |q' - q|_1 (inf: no bound)
        tops = []
        for ia, ib in pair_geoms:
            # a joint that carries both geometries moves them rigidly: it does not change d
            shared = supports[ia] & supports[ib]
            r = reach[ia] + reach[ib]
            for j in shared - {0}:
                joint = self.model.joints[j]
                r[joint.idx_v : joint.idx_v + joint.nv] = 0.0
            tops.append(float(r.max()) if len(r) else 0.0)
        self._top = np.array(tops)
        self._top_max = max(tops, default=0.0)  # inf: never lazy (_bounds)
        self.checks = [(k, params[k][0], params[k][1], tops[k]) for k in self.avoided.tolist()]
        self._ia = np.array([a for a, _ in pair_geoms], dtype=np.intp)
        self._ib = np.array([b for _, b in pair_geoms], dtype=np.intp)
        self._rsum = self._radii[self._ia] + self._radii[self._ib] if pair_geoms else np.zeros(0)
        self._detection = np.array([p[2] for p in params])
        # the broad phase's centres, homogeneous, in their joints' frames (the world's for
        # the obstacles, joint 0); per pair c_A - c_B = [M_1 .. M_c] (3, 4c) times its column
        # here, M_i the top rows of the placement of the i-th joint that carries geometries
        self._carriers = sorted(set(self._joints))
        self._carrier_of = np.array([self._carriers.index(j) for j in self._joints], dtype=np.intp)
        centres_h = [
            [*go.placement.act(c).tolist(), 1.0]
            for go, c in zip(geom.geometryObjects, self._centres, strict=True)
        ]
        self._centre_diff = np.zeros((4 * len(self._carriers), len(pair_geoms)))
        for k, (a, b) in enumerate(pair_geoms):
            ca, cb = 4 * int(self._carrier_of[a]), 4 * int(self._carrier_of[b])
            self._centre_diff[ca : ca + 4, k] += centres_h[a]
            self._centre_diff[cb : cb + 4, k] -= centres_h[b]
        self._gains = sorted({gain for _, gain, _, _ in self.checks})
        # per row: its pair, gain, margin, and the columns of the joints that carry each side
        self._row_pair = np.array([k for k, _, _, _ in self.checks], dtype=np.intp)
        self._gain = np.array([g for _, g, _, _ in self.checks])
        self._margin = np.array([m for _, _, m, _ in self.checks])
        nv = self.model.nv

        def carried(j: int) -> Array:
            mask = np.zeros(nv)
            for s in list(self.model.supports[j])[1:]:
                joint = self.model.joints[int(s)]
                mask[joint.idx_v : joint.idx_v + joint.nv] = 1.0
            return mask

        masks = [carried(j) for j in self._joints]
        self._masks = np.array(
            [[masks[pair_geoms[k][side]] for k in self._row_pair] for side in (0, 1)]
        ).reshape(2, -1, nv)
        # per run: the step of its last rows, per row its place in them, the witness normals
        # and points then (world, homogeneous) and the placements of the joints then
        # (rows_into)
        self._last: dict[int, tuple[int, dict[int, int], Array, Array]] = {}
        # per run the configuration and distances (or lower bounds) of its last evaluation:
        # d(q) >= d(q') - R |q - q'|_1 bounds the pairs that were far then (_bounds)
        self._seen: dict[int, tuple[Array, Array]] = {}
        # per row, the index into _carriers of the joints that carry its normal, p_A and p_B
        # (rows_into: the normal is A's)
        carrier_a = self._carrier_of[[pair_geoms[k][0] for k in self._row_pair]].reshape(-1)
        carrier_b = self._carrier_of[[pair_geoms[k][1] for k in self._row_pair]].reshape(-1)
        self._carrier_w = np.array([carrier_a, carrier_a, carrier_b], dtype=np.intp)
        # per pair (plain lists: read once per pair in rows_into's loop) its detection and
        # its row (-1: not avoided)
        row_of = [-1] * len(pair_geoms)
        for r, k in enumerate(self._row_pair.tolist()):
            row_of[k] = r
        self._row_of = row_of
        # per pair the distance under which it gets a row: its detection, -inf if not avoided
        self._within = [
            x if i >= 0 else -math.inf
            for x, i in zip(self._detection.tolist(), row_of, strict=True)
        ]
        self._all_rows = self._row_pair.tolist() == list(range(len(pair_geoms)))

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    def _place(self, q: Array, jacobians: bool = False) -> Array:
        """Forward kinematics at ``q`` (and every joint's world Jacobian, ``data.J``, with
        ``jacobians``), the geometries' placements; returns the placements ``(c, 4, 4)`` of the
        joints that carry geometries (``_carriers``)."""
        pin = self._pin
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)  # forward kinematics too
        else:
            pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata)
        oMi = self.data.oMi
        return np.array([oMi[j].homogeneous if j else _EYE for j in self._carriers])

    def _bounds(self, q: Array, H: Array, run: int | None, lazy: bool = False) -> Array:
        """The broad phase: per pair a lower bound of its distance at ``q``, the larger of
        ``|c_A - c_B| - rho_A - rho_B`` (the bounding spheres carried by their joints'
        placements ``H``, :meth:`_place`; one matrix product for all pairs) and, for a run
        evaluated before (at ``q'``, distances or bounds ``d'``), ``d' - R |q - q'|_1`` (``R``
        the pair's speed bound, as :meth:`bounds` uses it): near contact the spheres of the
        Panda's long links keep two thirds of its pairs, this one the few within reach.
        ``lazy``: the second bound alone while it is within :data:`LAZY_SLACK` of ``d'`` (the
        pairs whose bound falls within detection get coal's distance, which renews it)."""
        seen = self._seen.get(run) if run is not None else None
        if seen is not None:
            moved = sum(map(abs, self._pin.difference(self.model, seen[0], q).tolist()))
            if lazy and moved * self._top_max <= LAZY_SLACK:
                return seen[1] - self._top * moved
        D = np.dot(H[:, :3].transpose(1, 0, 2).reshape(3, -1), self._centre_diff)
        d = np.sqrt(np.add.reduce(D * D, 0)) - self._rsum
        if seen is not None:
            # fmax: an unbounded pair (R inf) that did not move gives nan, and keeps the spheres'
            np.fmax(d, seen[1] - self._top * moved, out=d)
        return d

    def distances(self, q: Array, exact: bool = False, run: int | None = None) -> list[float]:
        """Per pair its distance at ``q``: coal's for the pairs the broad phase finds within
        ``detection`` (all of them with ``exact``), the broad phase's lower bound (at least
        ``detection``) for the others; ``run``: the run whose evaluations these are (the
        broad phase bounds the distances from its last one, :meth:`_bounds`)."""
        if exact:
            pin = self._pin
            pin.computeDistances(self.model, self.data, self.geom, self.gdata, q)
            return [r.min_distance for r in self.gdata.distanceResults]
        d = self._bounds(q, self._place(q), run)
        compute, geom, gdata = self._pin.computeDistance, self.geom, self.gdata
        for k in np.flatnonzero(d < self._detection).tolist():
            d[k] = compute(geom, gdata, k).min_distance
        if run is not None:
            self._seen[run] = (q.copy(), d)
        return d.tolist()

    def _rows(
        self, q: Array, A: Array, c: Array, run: tuple[int, int] | None = None
    ) -> list[float]:
        """:meth:`rows_into`. The broad phase, coal's narrow phase on the pairs it keeps (one
        call each: reading a result back from a call on all pairs costs as much as computing
        it), then the rows' algebra in a few numpy calls over all rows at once: on ~12 rows
        each numpy call costs more than its arithmetic (:meth:`_side_rows`, :func:`_carry`)."""
        H = self._place(q, jacobians=True)
        d = self._bounds(q, H, None if run is None else run[0], lazy=True)
        compute, geom, gdata = self._pin.computeDistance, self.geom, self.gdata
        within, row_of = self._within, self._row_of
        rows: list[int] = []
        witness: list[Array] = []  # per row n, p_A, p_B (world), homogeneous
        near = (d < self._detection).nonzero()[0].tolist()
        exact = []
        for k in near:
            res = compute(geom, gdata, k)
            x = res.min_distance
            exact.append(x)
            if x < within[k]:
                rows.append(row_of[k])
                p_a, p_b = res.getNearestPoint1(), res.getNearestPoint2()
                witness += (res.normal, _ZERO, p_a, _ONE, p_b, _ONE)
        d[near] = exact
        if run is not None:
            self._seen[run[0]] = (q.copy(), d)
        n = len(self.checks)
        np.multiply(
            self._gain, (d if self._all_rows else d[self._row_pair]) - self._margin, out=c[:n]
        )
        A[:] = 0.0
        c[n:] = 1.0  # the rows of the step before's witness points: 0 <= 1 unless made below
        if not rows:
            if run is not None:
                self._last.pop(run[0], None)
            return d.tolist()
        r = np.array(rows, dtype=np.intp)
        V = np.concatenate(witness).reshape(-1, 3, 4).transpose(1, 0, 2)  # (3, rows, 4)
        J = self.data.J
        if run is None:
            A[r] = self._side_rows(V[..., :3], J, r)
            return d.tolist()
        # the step before's normals and points (world) carried by their bodies to q, by each
        # joint's motion since then, H H'^-1 (phi = n' (p_B - p_A) <= |p_B - p_A|)
        step_before, place, old, H_before = self._last.get(run[0], (None, {}, None, None))
        self._last[run[0]] = (run[1], {x: i for i, x in enumerate(rows)}, V, H)
        if step_before != run[1] - 1 or old is None or H_before is None:
            A[r] = self._side_rows(V[..., :3], J, r)
            return d.tolist()
        at = [place.get(x, -1) for x in rows]
        h = [i for i, x in enumerate(at) if x >= 0]
        if not h:
            A[r] = self._side_rows(V[..., :3], J, r)
            return d.tolist()
        r2 = r[h]
        # H H'^-1 = [R R'^T, t - R R'^T t'] (np.linalg.inv costs ten times these four)
        turned = np.matmul(H[:, :3, :3], H_before[:, :3, :3].transpose(0, 2, 1))
        shift = H[:, :3, 3:] - np.matmul(turned, H_before[:, :3, 3:])
        moved = np.concatenate((turned, shift), axis=2)
        Q = _carry(moved, old[:, [at[i] for i in h]], self._carrier_w[:, r2])
        phi = np.add.reduce(Q[0] * (Q[2] - Q[1]), 1)
        both = np.concatenate((V[..., :3], Q), axis=1)
        A[np.concatenate((r, n + r2))] = self._side_rows(both, J, np.concatenate((r, r2)))
        c[n + r2] = self._gain[r2] * (phi - self._margin[r2])
        return d.tolist()

    def _side_rows(self, P: Array, J: Array, rows: NDArray[np.intp]) -> Array:
        """``-J_d = n' J_A(p_A) - n' J_B(p_B)`` of ``rows`` (``P (3, m, 3)``: normals, points
        ``p_A``, ``p_B``), ``n' J_X(p) = n' J_lin + (p x n)' J_ang`` with every joint's world
        Jacobian ``data.J``'s columns of the joints that carry ``X``; ``p x n = vec(p n')
        E`` (:data:`_CROSS`): three matrix products for all rows and both sides."""
        normal, m = P[0], len(rows)
        along = np.dot(normal, J[:3])
        outer = (P[1:, :, :, None] * normal[:, None, :]).reshape(2 * m, 9)
        turn = np.dot(outer, np.dot(_CROSS, J[3:])).reshape(2, m, -1)
        sides = (along + turn) * self._masks[:, rows]
        return sides[0] - sides[1]

    @property
    def n_rows(self) -> int:
        """Two rows per avoided pair (:meth:`rows_into`)."""
        return 2 * len(self.checks)

    def rows_into(
        self, q: Array, A: Array, c: Array, run: tuple[int, int] | None = None
    ) -> list[float]:
        """The rows of the avoided pairs at ``q`` into ``A (2 r, nv)``, ``c (2 r,)``; returns
        every pair's distance (:meth:`distances`); ``run``: ``(run, step)`` of the closed loop.

        Rows ``0..r-1``: each pair's vector-field row at coal's witness points. Rows
        ``r..2r-1``: with ``run``, the same row at the witness points of that run's step before
        (if its rows were made then; carried by their bodies, the normal by ``A``'s),
        ``phi = n' (p_B - p_A)`` for ``d``.
        Between nearly parallel faces coal's witness points jump from one corner to another
        from step to step, and a row at one corner lets the other approach (the distance of
        polytopes is not differentiable there): the two rows hold both corners. Without
        ``run`` (or at a pair's first step within detection) these rows are ``0 <= 1``."""
        return self._rows(q, A, c, run)

    def bounds(self, d: list[float]) -> list[tuple[float, float, float]]:
        """:meth:`ObstacleRows.bounds` of these rows, one triple per gain: ``R / eta speed + R
        moved <= d - margin`` for every row is ``speed / eta + moved <= min (d - margin) / R``."""
        out = []
        for gain in self._gains:
            room = math.inf
            for k, g, margin, top in self.checks:
                if g != gain:
                    continue
                if math.isinf(top):
                    room = -math.inf
                elif top > 0.0:
                    room = min(room, (d[k] - margin) / top)
                elif d[k] < margin:  # a pair that cannot move: holds as it is or never
                    room = -math.inf
            out.append((1.0 / gain, 1.0, room))
        return out
