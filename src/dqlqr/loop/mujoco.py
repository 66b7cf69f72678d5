r"""The arm in MuJoCo: :class:`MujocoPlant`, the third plant of the closed loop.

The same arm the controller's kinematics come from: MuJoCo compiles the robot's own URDF (no
hand-written model), with

- its **collision** meshes, found through the robot's package directories as Pinocchio finds
  them (``package://pkg/path`` is ``<dir>/pkg/path`` for the first directory that has it;
  other paths relative to the URDF's folder); the visual ones discarded. A mesh format MuJoCo
  cannot read is an :class:`~dqlqr.errors.InputError` naming the file (exit 2);
- the URDF's inertias as they are (``inertiafromgeom = false``: a moving link without
  ``<inertial>`` is refused, as on the dynamic plant, never given an inertia from its geometry);
- the URDF's ``<dynamics damping friction>`` as MuJoCo's joint ``damping`` and ``frictionloss``
  (the dynamic plant has neither: see ``docs/howto/mujoco.md``);
- the robot's locked joints (the Panda's fingers) welded where Pinocchio locked them;
- the joint position limits not enforced by the engine (neither does the dynamic plant: the
  loop's ``[limits]`` does it on the command);
- the scenario's obstacles as geoms of the world body, and the arm's own links colliding with
  each other except the adjacent ones (bodies joined by a joint, or rigidly through fixed
  joints): the run reports its contacts.

Each plant step ``dt = step`` (MuJoCo's ``timestep``), with the held command ``c``:
``mj_step1`` computes the state's mass matrix ``M(q)`` and bias forces ``b(q, v)`` (and, for
``inner = "pd"``, the gravity torque ``g(q)`` as ``qfrc_gravcomp``), the inner loop's torque
is the dynamic plant's (``tau = M(q) Kv (c - v) + b(q, v)``, or ``Kv' (c - v) + g(q)``),
clipped to the URDF's ``effort``, applied as ``qfrc_applied``, and ``mj_step2`` integrates.
``integrator`` is MuJoCo's: ``"euler"`` (the default; semi-implicit Euler, the dynamic
plant's ``v <- v + qddot dt``, ``q <- q + v dt``, with joint damping implicit),
``"implicitfast"``, ``"implicit"`` or ``"rk4"`` (which cannot be split in two: ``mj_forward``
then ``mj_step``, the torque held over the four stages; about twice the cost).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError, MissingExtra
from dqlqr.loop.plant import DynamicPlant

Array = NDArray[np.float64]

#: MuJoCo's integrators, as ``[plant] integrator`` names them.
INTEGRATORS: tuple[str, ...] = ("euler", "implicitfast", "implicit", "rk4")


def _mujoco() -> Any:
    """Import and return :mod:`mujoco`, or raise :class:`MissingExtra` saying how to install."""
    try:
        import mujoco
    except ImportError:
        raise MissingExtra(
            'the mujoco plant needs MuJoCo: pip install "dqlqr[mujoco]" (or pip install mujoco)'
        ) from None
    return mujoco


# ---------------------------------------------------------------------- the model


def resolve_mesh(filename: str, urdf: Path, package_dirs: Sequence[str]) -> Path:
    """The file a URDF ``<mesh filename>`` names, found as Pinocchio finds it.

    ``package://pkg/rest`` is ``<d>/pkg/rest`` for the first of ``package_dirs`` that has it
    (a package directory *contains* the package folder); ``file://`` and absolute paths are
    taken as they are; anything else is relative to the URDF's folder.

    Raises
    ------
    InputError
        ``mesh: ...`` naming the file and the folders looked in, if it is not there.
    """
    if filename.startswith("package://"):
        rest = filename[len("package://") :]
        for d in package_dirs:
            candidate = Path(d) / rest
            if candidate.is_file():
                return candidate
        raise InputError.about(
            "mesh",
            f"{urdf}: the mesh {filename} is in none of the package directories "
            f"{', '.join(map(str, package_dirs)) or '(none given)'}; "
            "expected the folder containing the package folder (--package-dir)",
            value=filename,
        )
    path = Path(filename[len("file://") :] if filename.startswith("file://") else filename)
    if not path.is_absolute():
        path = urdf.parent / path
    if not path.is_file():
        raise InputError.about(
            "mesh", f"{urdf}: the mesh file {path} does not exist", value=filename
        )
    return path


def _urdf_for_mujoco(robot: Any) -> str:
    """The robot's URDF text for MuJoCo: visual elements removed, mesh files resolved to
    absolute paths, and the ``<mujoco><compiler>`` settings of the module docstring."""
    urdf = getattr(robot, "urdf_path", None)
    if urdf is None:
        raise InputError.about(
            "kind",
            f"robot {robot.name!r} has no URDF file: the mujoco plant loads the arm from its "
            "URDF (load it with load_robot(urdf=...))",
        )
    urdf = Path(urdf)
    root = ET.parse(urdf).getroot()
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    for mesh in root.iter("mesh"):
        mesh.set("filename", str(resolve_mesh(mesh.get("filename", ""), urdf, robot.package_dirs)))
    for old in root.findall("mujoco"):
        root.remove(old)
    compiler = ET.SubElement(ET.SubElement(root, "mujoco"), "compiler")
    compiler.attrib.update(
        discardvisual="true",
        strippath="false",
        fusestatic="false",
        inertiafromgeom="false",
        balanceinertia="false",
    )
    return ET.tostring(root, encoding="unicode")


def build_model(
    robot: Any,
    *,
    step: float,
    integrator: str = "euler",
    obstacles: Sequence[Any] = (),
    gravity_torque: bool = False,
    contacts: bool = True,
) -> Any:
    """The compiled ``mujoco.MjModel`` of ``robot`` (module docstring) at the timestep ``step``.

    ``obstacles`` become geoms of the world body (:func:`add_obstacle`). ``gravity_torque``
    makes MuJoCo compute ``g(q)`` into ``qfrc_gravcomp`` each step without applying it (the PD
    inner loop's feed-forward). ``contacts = False`` turns MuJoCo's collisions off (the arm
    passes through itself and the obstacles, as on the dynamic plant).

    Raises
    ------
    InputError
        ``mesh: ...`` for a mesh file that is missing or in a format MuJoCo cannot read
        (naming it); ``kind: ...`` for a URDF MuJoCo refuses, or joints that do not match the
        robot's.
    """
    mujoco = _mujoco()
    text = _urdf_for_mujoco(robot)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except ValueError as exc:
        raise _model_error(robot, exc) from None
    _lock_joints(spec, robot)
    _exclude_adjacent(spec)
    for obstacle in obstacles:
        if getattr(obstacle, "kind", None) == "self":
            _exclude_all_but(spec, obstacle.arm_model)
        else:
            add_obstacle(spec, obstacle)
    if gravity_torque:
        for body in spec.bodies:
            body.gravcomp = 1.0
        for joint in spec.joints:
            joint.actgravcomp = True  # computed, left to actuators: none, actuation is off
    spec.option.timestep = float(step)
    spec.option.integrator = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }[integrator]
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    # The model has no actuators: the inner loop's torque is qfrc_applied. With actuation off,
    # nothing the engine routes to actuators is applied: MuJoCo 4.2 adds the gravity routed by
    # actgravcomp into qfrc_actuator even with no actuator (4.1 did not), which compensated
    # gravity twice in the PD loop (UR5 Err. +15%, Panda +119% against the dynamic plant).
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    if not contacts:
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise _model_error(robot, exc) from None
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    if names != list(robot.joint_names):
        raise InputError.about(
            "kind",
            f"robot {robot.name!r}: MuJoCo's joints {names} are not the robot's "
            f"{list(robot.joint_names)} in the same order",
        )
    return model


def _model_error(robot: Any, exc: ValueError) -> InputError:
    text = str(exc)
    found = re.search(r"no decoder found for mesh file '([^']+)'", text)
    if found:
        return InputError.about(
            "mesh",
            f"{robot.urdf_path}: MuJoCo cannot read the mesh file {found.group(1)} (it reads "
            "STL, OBJ and MSH); expected a collision mesh in one of those formats",
            value=found.group(1),
        )
    first = text.splitlines()[0] if text else repr(exc)
    return InputError.about("kind", f"MuJoCo cannot load {robot.urdf_path}: {first}")


def _lock_joints(spec: Any, robot: Any) -> None:
    """Delete the robot's locked joints (and the equalities naming them, the URDF's mimics),
    placing each locked body relative to its parent where Pinocchio's reduced model has it."""
    locked = set(getattr(robot, "locked_joints", ()))
    if not locked:
        return
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, robot.neutral())
    for joint in list(spec.joints):
        if joint.name not in locked:
            continue
        body, parent = joint.parent, joint.parent.parent
        child_pose = data.oMf[model.getFrameId(body.name)]
        parent_pose = data.oMf[model.getFrameId(parent.name)]
        rel = parent_pose.actInv(child_pose)
        body.pos = np.array(rel.translation)
        body.quat = pin.Quaternion(rel.rotation).coeffs()[[3, 0, 1, 2]]
        spec.delete(joint)
    for eq in list(spec.equalities):
        if eq.name1 in locked or eq.name2 in locked:
            spec.delete(eq)


def _exclude_adjacent(spec: Any) -> None:
    """Exclude the contacts between adjacent links: bodies of one rigid group (joined by fixed
    joints) or of a group and its parent group (joined by one joint). MuJoCo already skips a
    body and its parent and two bodies fixed to the world; every other pair of links collides."""

    parent = {b.name: (b.parent.name if b.parent is not None else None) for b in spec.bodies}
    moving = {b.name for b in spec.bodies if b.joints}

    def group(name: str | None) -> str | None:
        """The body that carries the joint moving ``name`` (``world`` for fixed bodies)."""
        while name is not None and name not in moving and parent.get(name) is not None:
            name = parent[name]
        return name

    bodies = [b.name for b in spec.bodies if b.name != "world" and b.geoms]
    for i, a in enumerate(bodies):
        for b in bodies[i + 1 :]:
            ga, gb = group(a), group(b)
            if ga == gb or group(parent.get(ga)) == gb or group(parent.get(gb)) == ga:
                spec.add_exclude(bodyname1=a, bodyname2=b)


def _exclude_all_but(spec: Any, arm: Any) -> None:
    """Exclude the contacts between the links that are not a self-collision pair of ``arm``
    (:class:`~dqlqr.constraints.collision.ArmGeometry`: the SRDF's disabled pairs, ...), so
    that MuJoCo's self-contacts judge the same pairs as the controller's rows."""
    if arm is None:
        return
    keep = {frozenset((arm.objects[a][1], arm.objects[b][1])) for a, b in arm.pairs}
    done = {frozenset((e.bodyname1, e.bodyname2)) for e in spec.excludes}
    bodies = [b.name for b in spec.bodies if b.name != "world" and b.geoms]
    for i, a in enumerate(bodies):
        for b in bodies[i + 1 :]:
            pair = frozenset((a, b))
            if pair not in keep and pair not in done:
                spec.add_exclude(bodyname1=a, bodyname2=b)


def _quat(R: Any) -> Array:
    """MuJoCo's quaternion ``[w, x, y, z]`` of a rotation matrix."""
    quat = np.zeros(4)
    _mujoco().mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return quat


def add_obstacle(spec: Any, obstacle: Any) -> None:
    """Add ``obstacle`` (a :class:`~dqlqr.constraints.Plane` or
    :class:`~dqlqr.constraints.Sphere`) to the world body of ``spec`` as a geom of its name.

    A plane (``point``, unit ``normal`` towards the free side) becomes MuJoCo's plane geom,
    which collides as the half-space behind it (its size only draws it); a sphere a sphere.
    The obstacle's ``margin`` is the controller's business: MuJoCo's contacts are the
    surfaces' own.
    """
    mujoco = _mujoco()
    kind = getattr(obstacle, "kind", None)
    name = str(getattr(obstacle, "name", "") or f"obstacle {len(spec.geoms)}")
    if kind == "plane":
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, np.asarray(obstacle.normal, dtype=np.float64))
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[2.0, 2.0, 0.01],
            pos=np.asarray(obstacle.point, dtype=np.float64),
            quat=quat,
        )
    elif kind == "sphere":
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[float(obstacle.radius), 0.0, 0.0],
            pos=np.asarray(obstacle.center, dtype=np.float64),
        )
    elif kind in ("box", "capsule", "cylinder", "mesh"):
        # the shapes as coal has them (dqlqr.constraints.obstacles); a mesh collides as its
        # convex hull in MuJoCo too
        geom = mujoco.mjtGeom
        extra: dict[str, Any] = {}
        if kind == "box":
            extra = {"type": geom.mjGEOM_BOX, "size": 0.5 * np.asarray(obstacle.size)}
        elif kind in ("capsule", "cylinder"):
            extra = {
                "type": geom.mjGEOM_CAPSULE if kind == "capsule" else geom.mjGEOM_CYLINDER,
                "size": [obstacle.radius, 0.5 * obstacle.length, 0.0],
            }
        else:
            mesh = spec.add_mesh(name=f"{name} mesh", file=str(obstacle.path))
            mesh.scale = [float(obstacle.scale)] * 3
            extra = {"type": geom.mjGEOM_MESH, "meshname": f"{name} mesh"}
        spec.worldbody.add_geom(
            name=name,
            pos=np.asarray(obstacle.center, dtype=np.float64),
            quat=_quat(obstacle.rotation_matrix),
            **extra,
        )
    else:
        raise InputError.about(
            "obstacles",
            f"the mujoco plant takes planes, spheres and shapes, got {kind!r}",
            value=kind,
        )


# ---------------------------------------------------------------------- the plant


class MujocoPlant(DynamicPlant):
    r"""The arm in MuJoCo behind the dynamic plant's joint-velocity loop, for ``m`` runs.

    The settings, the latency FIFO, the noise, the torque limits and the records are
    :class:`~dqlqr.loop.plant.DynamicPlant`'s (its docstring); the model and the integration
    are MuJoCo's (module docstring): one ``MjData`` per run of the batch.

    Besides the dynamic plant's records, per control period: ``contacts`` (the most contacts
    at any plant step of the period) and ``penetration`` (the deepest, m, ``>= 0``), counting
    the arm's contacts with the obstacles and between its non-adjacent links.

    Parameters
    ----------
    integrator
        MuJoCo's integrator, one of :data:`INTEGRATORS`.
    contacts
        False: no collisions at all (the arm passes through itself and the obstacles, as on
        the dynamic plant); the contact records stay zero.
    obstacles
        The scenario's obstacles (:class:`~dqlqr.constraints.Plane`,
        :class:`~dqlqr.constraints.Sphere`), as geoms of the world (:func:`add_obstacle`).
    **settings
        The :class:`~dqlqr.loop.plant.DynamicPlant` settings (``step``, ``inner``,
        ``bandwidth``, ``torque_limits``, ``latency``, ``noise``, ``seed``).
    """

    kind = "mujoco"

    def __init__(
        self,
        *,
        integrator: str = "euler",
        contacts: bool = True,
        obstacles: Sequence[Any] = (),
        **settings: Any,
    ) -> None:
        super().__init__(**settings)
        if integrator not in INTEGRATORS:
            raise InputError.about(
                "integrator", f"expected one of {', '.join(INTEGRATORS)}, got {integrator!r}"
            )
        if not isinstance(contacts, bool | np.bool_):
            raise InputError.about("contacts", f"expected true or false, got {contacts!r}")
        self.integrator = integrator
        self.contacts = bool(contacts)
        self.obstacles = tuple(obstacles)
        self.settings["integrator"] = integrator
        self.settings["contacts"] = self.contacts

    def check_robot(self, robot: Any) -> None:
        """The dynamic plant's checks (inertias, effort limits), then the model compiles."""
        super().check_robot(robot)
        self._model_for(robot)

    def _model_for(self, robot: Any) -> Any:
        key = (id(robot), self.step, self.integrator, self.inner, self.contacts)
        if getattr(self, "_model_key", None) != key:
            self._model = build_model(
                robot,
                step=self.step,
                integrator=self.integrator,
                obstacles=self.obstacles,
                gravity_torque=self.inner == "pd",
                contacts=self.contacts,
            )
            self._model_key = key
        return self._model

    def start(self, robot: Any, q0: Array, step: float, n_steps: int) -> None:
        mujoco = _mujoco()
        self.check_robot(robot)
        q0 = np.array(q0, dtype=np.float64, ndmin=2)
        m, nv = q0.shape[0], robot.nv
        self.n_sub = self.substeps(step)
        self.robot, self.m, self.n_steps, self.k = robot, m, int(n_steps), 0
        self._setup_runs(m)
        self._mj = mujoco
        model = self._model_for(robot)
        self._angles = robot.nq != nv  # MuJoCo's hinge angle against Pinocchio's (cos, sin)
        self._datas = [mujoco.MjData(model) for _ in range(m)]
        self.effort = np.asarray(robot.model.effortLimit, dtype=np.float64).copy()
        self._limit = self.effort if self.torque_limits else None
        self.q, self.v = q0.copy(), np.zeros((m, nv))
        for d, qi in zip(self._datas, q0, strict=True):
            d.qpos[:] = robot.angles(qi) if self._angles else qi
            mujoco.mj_forward(model, d)
        if self.inner == "pd":
            M = np.zeros((nv, nv))
            diag = []
            for d in self._datas:
                mujoco.mj_fullM(model, d, M)
                diag.append(np.diag(M).copy())
            self._kv_pd = self._kv * np.array(diag)
        self._allocate(m, nv, robot.nq)
        # the hot path's pieces, looked up once: MuJoCo's calls, each run's arrays (views into
        # its MjData, valid as long as it lives), the gain of each run's loop
        self._rk4 = self.integrator == "rk4"
        self._first = mujoco.mj_forward if self._rk4 else mujoco.mj_step1
        self._second = mujoco.mj_step if self._rk4 else mujoco.mj_step2
        self._mulM = mujoco.mj_mulM
        self._views = [(d, d.qvel, d.qfrc_applied, d.qacc) for d in self._datas]
        self._computed_torque = self.inner == "computed_torque"
        self._gain = np.broadcast_to(self._kv, (m, nv)) if self._computed_torque else self._kv_pd
        self._neg_limit = -self.effort
        self._prev = np.array([d.qfrc_bias for d in self._datas])  # at rest, g(q0)
        self._err = np.zeros(nv)
        self._ncon = np.zeros(m, dtype=np.int64)
        self._depth = np.zeros(m)
        K = self.n_steps + 1
        self._rec["contacts"] = np.zeros((m, K), dtype=np.int64)
        self._rec["penetration"] = np.zeros((m, K))
        self._pairs: list[dict[str, int]] = [{} for _ in range(m)]
        # per geom, for the pair table: its link's name, or an obstacle's own (world geoms)
        obj = mujoco.mjtObj
        self._geom_name = [
            str(mujoco.mj_id2name(model, obj.mjOBJ_GEOM, g) or "world")
            if model.geom_bodyid[g] == 0
            else str(mujoco.mj_id2name(model, obj.mjOBJ_BODY, model.geom_bodyid[g]))
            for g in range(model.ngeom)
        ]
        self._start_contacts = [self._touching(d) for d in self._datas]  # at q0 (mj_forward)
        self._measure()

    def apply(self, qdot: Array, step: float) -> None:
        self._ncon[:] = 0
        self._depth[:] = 0.0
        k = self.k
        super().apply(qdot, step)
        self._rec["contacts"][:, k] = self._ncon
        self._rec["penetration"][:, k] = self._depth

    def follow(self, qdot: Array, n_steps: int) -> None:
        """Follow the held command ``qdot (m, nv)`` for ``n_steps`` plant steps (the inner
        loop, the limits, the contacts counted), then measure: the live arm's stepping, with
        no latency FIFO and no per-period records (:class:`MujocoArm`)."""
        cmd = np.asarray(qdot, dtype=np.float64)
        for _ in range(n_steps):
            self._substep(cmd, self.n_sub - 1)
        self._measure()

    def records(self) -> dict[str, Array]:
        k = min(self.k, self.n_steps)
        out = super().records()
        for i, d in enumerate(self._datas):
            out["contacts"][i, k], out["penetration"][i, k] = self._contacts(i, d)
        return out

    def describe(self, run: int | None = None) -> dict[str, Any]:
        """The dynamic plant's description with MuJoCo's integrator, whether contacts are
        modelled and the obstacles' names; after a run, for run ``run``, its contact summary
        (``contacts``, :func:`dqlqr.metrics.contact_summary`) and the touching pairs with the
        number of plant steps each touched (``contact_pairs``)."""
        out = super().describe(run)
        out["integrator"] = f"MuJoCo {self.integrator}"
        out["engine"] = f"mujoco {_mujoco().__version__}"
        out["contacts_modelled"] = self.contacts
        out["obstacles"] = [str(getattr(o, "name", o)) for o in self.obstacles]
        if run is not None and hasattr(self, "_datas"):
            from dqlqr.metrics import contact_summary

            k = min(self.k, self.n_steps)
            t = np.arange(k + 1) * (self.n_sub * self.step)
            rec = {name: self._rec[name][run, : k + 1] for name in ("contacts", "penetration")}
            out["contacts"] = contact_summary(t, rec)
            out["contact_pairs"] = dict(sorted(self._pairs[run].items()))
            out["start_contacts"] = self._start_contacts[run]
        return out

    def _touching(self, d: Any) -> list[dict[str, Any]]:
        """The pairs in contact in ``d`` now, ``[{"pair", "depth"}]`` (as the pair table names
        them; the deepest contact of each, m, ``>= 0``), deepest first."""
        n, contact, names = int(d.ncon), d.contact, self._geom_name
        depth: dict[str, float] = {}
        for g1, g2, dist in zip(
            contact.geom1[:n], contact.geom2[:n], contact.dist[:n], strict=True
        ):
            key = f"{names[g1]}/{names[g2]}"
            depth[key] = max(depth.get(key, 0.0), -float(dist))
        return [
            {"pair": key, "depth": v}
            for key, v in sorted(depth.items(), key=lambda kv: (-kv[1], kv[0]))
        ]

    # ------------------------------------------------------------------ the arm

    def advance_with_torque(self, tau: Array, n_substeps: int) -> None:
        """Integrate the arm under the joint torques ``tau (m, nv)`` (no inner loop, no
        limits) for ``n_substeps`` plant steps: MuJoCo's integrator alone."""
        mujoco, model = self._mj, self._model
        t = np.broadcast_to(tau, self.v.shape)
        for i, d in enumerate(self._datas):
            d.qfrc_applied[:] = t[i]
            for _ in range(n_substeps):
                mujoco.mj_step(model, d)
                if d.ncon:
                    n, depth = self._contacts(i, d)
                    self._ncon[i] = max(self._ncon[i], n)
                    self._depth[i] = max(self._depth[i], depth)
        self._sync()

    def _substep(self, cmd: Array, i: int) -> None:
        """Plant step ``i`` of the period for every run: MuJoCo's state terms (``mj_step1``, or
        ``mj_forward`` for rk4), the inner loop's torque into the period's row ``i``, the
        limits, and MuJoCo's integration (``mj_step2``, or ``mj_step`` for rk4)."""
        first, second, model = self._first, self._second, self._model
        raw, err, limit = self._raw[i], self._err, self._limit
        for r, (d, qvel, qfrc_applied, qacc) in enumerate(self._views):
            first(model, d)
            out = self._torque(r, d, cmd[r], qvel, raw[r], err)
            if limit is None:
                qfrc_applied[:] = out
            else:
                np.minimum(out, limit, out=qfrc_applied)
                np.maximum(qfrc_applied, self._neg_limit, out=qfrc_applied)
            if i == 0 and self._rk4:
                self._mj.mj_forwardSkip(model, d, self._mj.mjtStage.mjSTAGE_VEL, 0)
            second(model, d)
            if i == 0:
                self._acc[r] = qacc  # Euler and implicit: the step's; rk4: mj_forwardSkip's
            if d.ncon:
                n, depth = self._contacts(r, d)
                self._ncon[r] = max(self._ncon[r], n)
                self._depth[r] = max(self._depth[r], depth)
        if i == self.n_sub - 1:
            self._sync()

    def _torque(self, r: int, d: Any, c: Array, qvel: Array, out: Array, err: Array) -> Array:
        """The inner loop's torque of run ``r`` into ``out``: ``M Kv (c - v) + b`` or
        ``Kv' (c - v) + g`` (``d`` after ``mj_step1``/``mj_forward``)."""
        np.subtract(c, qvel, out=err)
        err *= self._gain[r]
        if self._computed_torque:
            self._mulM(self._model, d, out, err)
            out += d.qfrc_bias
        else:
            np.add(err, d.qfrc_gravcomp, out=out)
        return out

    def _final_torque_and_acc(self) -> tuple[Array, Array, Array]:
        """At the state reached: the inner loop's torque under the last command (unclipped,
        applied) and the acceleration it gives, from ``mj_forward``."""
        mujoco, model = self._mj, self._model
        raw = np.zeros_like(self.v)
        applied = np.zeros_like(self.v)
        acc = np.zeros_like(self.v)
        for r, d in enumerate(self._datas):
            mujoco.mj_forward(model, d)
            self._torque(r, d, self._cmd[r], d.qvel, raw[r], self._err)
            limit = self._limit
            applied[r] = raw[r] if limit is None else np.clip(raw[r], -limit, limit)
            d.qfrc_applied[:] = applied[r]
            mujoco.mj_forward(model, d)
            acc[r] = d.qacc
        return raw, applied, acc

    def _contacts(self, r: int, d: Any) -> tuple[int, float]:
        """The contacts of run ``r`` now: how many, the deepest penetration (m), and each
        touching pair (``"link/link"``, ``"obstacle/link"``) counted once into the run's pair
        table."""
        n = int(d.ncon)
        if n == 0:
            return 0, 0.0
        contact, names = d.contact, self._geom_name
        pairs = self._pairs[r]
        for key in {
            f"{names[g1]}/{names[g2]}"
            for g1, g2 in zip(contact.geom1[:n], contact.geom2[:n], strict=True)
        }:
            pairs[key] = pairs.get(key, 0) + 1
        return n, max(0.0, -float(np.min(contact.dist[:n])))

    def _sync(self) -> None:
        """The runs' ``(q, v)`` from MuJoCo's ``qpos``, ``qvel``."""
        for r, d in enumerate(self._datas):
            self.q[r] = self.robot.configuration(d.qpos) if self._angles else d.qpos
            self.v[r] = d.qvel


class MujocoArm:
    """``dqlqr run --arm mujoco``: an arm in MuJoCo stepped to the wall clock (the live loop's
    arm protocol, :mod:`dqlqr.live.arm`: ``read``, ``command``, ``stop``).

    Its time is the seconds since its first :meth:`read`, in whole plant steps: each read first
    advances MuJoCo by the plant steps that fit in the time passed (:meth:`MujocoPlant.follow`:
    the inner loop under the held command, the torque limits, the contacts), then measures
    (with the plant's noise). The plant's ``latency`` is not used: the live loop's own delays
    are the latency.

    Parameters
    ----------
    robot, q0
        The arm and its start configuration.
    plant
        The :class:`MujocoPlant` (its settings and obstacles).
    clock
        The clock, ``time.monotonic`` by default.
    """

    def __init__(
        self, robot: Any, q0: Any, plant: MujocoPlant, *, clock: Any = None, **_: Any
    ) -> None:
        import time

        self.robot, self.plant = robot, plant
        self.clock = time.monotonic if clock is None else clock
        q = robot.check_q(q0, "q0")
        plant.start(robot, q[None], plant.step, 1)
        self._qdot = np.zeros((1, robot.nv))
        self._t0: float | None = None
        self._steps = 0
        self.stopped = False
        self._contacts: list[int] = []
        self._depths: list[float] = []

    def read(self) -> tuple[float, Array]:
        """The arm's time (s since the first read) and its measured ``q`` after following the
        held command until now."""
        now = self.clock()
        if self._t0 is None:
            self._t0 = now
        due = int((now - self._t0) / self.plant.step)
        plant = self.plant
        plant._ncon[:] = 0
        plant._depth[:] = 0.0
        if due > self._steps:
            plant.follow(self._qdot, due - self._steps)
            self._steps = due
        self._contacts.append(int(plant._ncon[0]))
        self._depths.append(float(plant._depth[0]))
        return self._steps * plant.step, plant.measured()[0].copy()

    def records(self) -> dict[str, Array]:
        """Per read, as the offline plant records them per period: ``contacts`` (the most at
        a plant step since the read before) and ``penetration`` (the deepest, m): the live
        loop keeps them in its trace (:func:`dqlqr.metrics.contact_summary`)."""
        return {
            "contacts": np.array(self._contacts, dtype=np.int64),
            "penetration": np.array(self._depths),
        }

    def command(self, qdot: Array) -> None:
        """Hold ``qdot`` (nv,) from now on."""
        self._qdot = np.array(qdot, dtype=np.float64).reshape(1, -1)

    def stop(self) -> None:
        """Zero velocity: the inner loop brakes the arm and holds it against gravity."""
        self._qdot = np.zeros((1, self.robot.nv))
        self.stopped = True


def live_arm(scenario: Any, **options: Any) -> MujocoArm:
    """The :data:`dqlqr.live.arm.ARMS` factory of ``--arm mujoco``: the scenario's arm at its
    ``q0`` in MuJoCo, on its mujoco plant (``[plant] kind = "mujoco"``), else on a default
    :class:`MujocoPlant` with the scenario's obstacles; ``options`` (``clock``) to
    :class:`MujocoArm` (``duration`` is not needed: nothing is recorded per step)."""
    plant = scenario.plant
    if not isinstance(plant, MujocoPlant):
        plant = MujocoPlant(obstacles=tuple(getattr(scenario, "obstacles", ())))
    return MujocoArm(scenario.robot, scenario.q0, plant, **options)


def tool_placement(model: Any, q: Array, frame: str) -> tuple[Array, Array]:
    """MuJoCo's world position ``(3,)`` and rotation ``(3, 3)`` of the body ``frame`` at the
    joint angles ``q`` (MuJoCo's ``qpos``): the tool frame as MuJoCo computes it."""
    mujoco = _mujoco()
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame)
    if body < 0:
        raise InputError.about("frame", f"MuJoCo's model has no body {frame!r}", value=frame)
    return data.xpos[body].copy(), data.xmat[body].reshape(3, 3).copy()


__all__ = [
    "INTEGRATORS",
    "MujocoArm",
    "MujocoPlant",
    "add_obstacle",
    "build_model",
    "live_arm",
    "resolve_mesh",
    "tool_placement",
]
