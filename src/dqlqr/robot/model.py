"""Robots from URDF files and the built-in registry: :func:`load_robot` and its helpers.

A built-in robot is a URDF shipped in dqlqr's ``urdf/`` folder (the paper's COMAU Smart Six) or
one of example-robot-data's arms, with its tool frame and locked joints; any other arm comes from
its URDF, a tool frame and the folders its ``package://`` meshes are found in.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr import section4
from dqlqr.errors import FrameNotFound, InputError, RobotError
from dqlqr.robot.kinematics import Robot

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BuiltinRobot:
    """A robot that ``load_robot(name)`` knows: where it comes from and its tool frame."""

    name: str
    frame: str
    source: str
    description: str
    urdf: str | None = None  # a file in dqlqr's urdf/ folder
    erd_loader: str | None = None  # an example_robot_data.robots_loader class name
    locked_joints: tuple[str, ...] = ()
    home: tuple[float, ...] | None = None


#: The built-in robots by name (``dqlqr robots`` lists them).
BUILTINS: dict[str, BuiltinRobot] = {
    b.name: b
    for b in [
        BuiltinRobot(
            "comau_smart_six",
            "tool",
            "dqlqr",
            "COMAU Smart Six (the paper's arm, DQ Robotics' DH)",
            urdf="comau_smart_six.urdf",
            home=section4.THETA0,
        ),
        # the other arms' homes: comfortable poses, away from singularities and limits, from
        # which each tracks the paper's reference placed there (tests/test_robustness.py)
        *(
            BuiltinRobot(
                name,
                "tool0",
                "example-robot-data",
                f"Universal Robots {name.upper()}",
                erd_loader=f"{name.upper()}Loader",
                home=(0.0, -1.2, 1.6, -1.9, -1.57, 0.3),
            )
            for name in ("ur3", "ur5", "ur10")
        ),
        BuiltinRobot(
            "panda",
            "panda_hand_tcp",
            "example-robot-data",
            "Franka Emika Panda, 7-joint arm (fingers locked)",
            erd_loader="PandaLoader",
            locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
            home=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
        ),
        BuiltinRobot(
            "xarm7",
            "link_eef",
            "example-robot-data",
            "UFactory xArm 7",
            erd_loader="xArm7Loader",
            home=(0.0, -0.3, 0.0, 0.8, 0.0, 1.1, 0.0),
        ),
    ]
}


def urdf_dir() -> Path:
    """The folder of the URDF files shipped with dqlqr (inside the wheel, or the source tree)."""
    packaged = resources.files("dqlqr") / "urdf"
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[3] / "urdf"


def builtin_names() -> list[str]:
    """Names accepted by ``load_robot(name)``."""
    return list(BUILTINS)


def load_robot(
    name: str | None = None,
    *,
    urdf: str | Path | None = None,
    frame: str | None = None,
    package_dirs: Sequence[str | Path] = (),
    locked_joints: Sequence[str] = (),
) -> Robot:
    """Load a built-in robot by name, or any arm from a URDF file.

    Parameters
    ----------
    name
        A built-in (see :data:`BUILTINS` or ``dqlqr robots``), e.g. ``"comau_smart_six"``.
    urdf, frame, package_dirs
        Instead of ``name``: a URDF file, the tool frame, and the folders that *contain* the
        ``package://`` folders its meshes refer to (default: the URDF's folder and its parents).
    locked_joints
        Joints to lock at their neutral position (a reduced model), e.g. gripper fingers.
    """
    if (name is None) == (urdf is None):
        raise InputError.about(
            "load_robot", "give either a built-in name or urdf=PATH (with frame=NAME)"
        )
    if name is not None:
        return _checked_frame(_load_builtin(builtin(name), frame))
    assert urdf is not None
    if frame is None:
        raise InputError.about(
            "load_robot", f"urdf={str(urdf)!r} needs frame=NAME (the tool frame)"
        )
    for d in package_dirs:
        if not Path(d).is_dir():
            raise RobotError.about(
                "package_dirs",
                f"{d}: no such folder (expected folders that contain the "
                "package:// folders the URDF's meshes name)",
            )
    robot = _load_urdf(Path(urdf), frame, package_dirs, locked_joints, name=Path(urdf).stem)
    return _checked_frame(robot)


def builtin(name: str) -> BuiltinRobot:
    """The built-in robot ``name`` (case-insensitive), or a :class:`RobotError` with the nearest."""
    spec = BUILTINS.get(name) or BUILTINS.get(name.strip().lower())
    if spec is None:
        close = difflib.get_close_matches(name.strip().lower(), list(BUILTINS), n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise RobotError(f"unknown robot {name!r}.{hint} Built-in robots: {', '.join(BUILTINS)}")
    return spec


def _checked_frame(robot: Robot) -> Robot:
    """``robot``, unless no joint moves its tool frame (then the pose would never change)."""
    if int(robot.model.frames[robot.frame_id].parentJoint) == 0:
        raise FrameNotFound(
            f"frame {robot.frame!r} of robot {robot.name!r} is fixed to the base: no joint moves "
            f"it, so the controller could never move it; expected a frame on the arm, e.g. "
            f"{', '.join(_tool_candidates(robot.model)) or '(none: no joint moves any frame)'} "
            "(`dqlqr robots --urdf FILE` lists every frame)"
        )
    return robot


def _tool_candidates(model: Any) -> list[str]:
    """Up to three body frames on the chain's last joint, tool-like names first."""
    import pinocchio as pin

    last = max((int(f.parentJoint) for f in model.frames), default=0)
    if last == 0:
        return []
    names = [
        f.name
        for f in model.frames
        if int(f.parentJoint) == last and f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)
    ]
    tool_like = ("tool", "tcp", "end_effector", "eef", "ee", "flange", "hand")
    names.sort(key=lambda n: not any(k in n.lower() for k in tool_like))
    return names[:3]


def robot_from_spec(
    spec: dict[str, Any], package_dirs: Sequence[str | Path] | None = None
) -> Robot:
    """Load the robot described by :meth:`Robot.spec` (as stored in trace and schedule files).

    ``package_dirs`` replaces the recorded ones (the URDF or its meshes have moved): the meshes
    are looked up there, and so is the URDF (by its file name, in each folder and below) when
    it is no longer where the spec says.
    """
    if spec.get("urdf"):
        urdf = Path(spec["urdf"])
        dirs = spec.get("package_dirs", ()) if package_dirs is None else package_dirs
        if package_dirs is not None and not urdf.is_file():
            urdf = _find_urdf(urdf.name, package_dirs) or urdf
        if not urdf.is_file():
            where = ", ".join(map(str, package_dirs)) if package_dirs else ""
            raise RobotError(
                f"{spec['urdf']}: the robot's URDF file is not there any more"
                + (f" nor under {where}" if where else "")
                + "; give the folder it moved to with --package-dir"
            )
        return load_robot(
            urdf=urdf,
            frame=spec["frame"],
            package_dirs=[d for d in dirs if Path(d).is_dir()] if package_dirs is None else dirs,
            locked_joints=spec.get("locked_joints", ()),
        )
    return load_robot(str(spec.get("name")), frame=spec.get("frame"))


def _find_urdf(name: str, folders: Sequence[str | Path]) -> Path | None:
    for folder in folders:
        direct = Path(folder) / name
        if direct.is_file():
            return direct
        for found in sorted(Path(folder).rglob(name)):
            if found.is_file():
                return found
    return None


def _load_builtin(spec: BuiltinRobot, frame: str | None) -> Robot:
    if spec.urdf is not None:
        robot = _load_urdf(
            urdf_dir() / spec.urdf, frame or spec.frame, (), spec.locked_joints, name=spec.name
        )
    else:
        from example_robot_data import robots_loader

        # by loader class, not erd.load(name): example-robot-data 5.0 maps "ur3" to the UR5
        wrapper = getattr(robots_loader, str(spec.erd_loader))().robot
        model, visual, collision = wrapper.model, wrapper.visual_model, wrapper.collision_model
        if spec.locked_joints:
            model, visual, collision = _reduce(
                model, visual, collision, spec.locked_joints, np.asarray(wrapper.q0), spec.name
            )
        robot = Robot(
            model,
            frame or spec.frame,
            name=spec.name,
            urdf_path=Path(wrapper.urdf),
            package_dirs=(_erd_package_dir(Path(wrapper.urdf)),),
            locked_joints=spec.locked_joints,
            visual_model=visual,
            collision_model=collision,
        )
    if spec.home is not None:
        robot.home = np.array(spec.home)
    robot.builtin = True
    return robot


def _erd_package_dir(urdf: Path) -> str:
    """The folder containing ``example-robot-data``, which its ``package://`` meshes name."""
    resolved = urdf.resolve()
    for parent in resolved.parents:
        if parent.name == "example-robot-data":
            return str(parent.parent)
    return str(resolved.parent)


def describe_urdf(path: str | Path) -> dict[str, Any]:
    """What a URDF offers to a scenario: its joints (types, limits) and the frames they move.

    ``{"robot", "urdf", "nq", "nv", "joints": [Robot.describe_joints() rows], "frames": [...]}``;
    ``frames`` are the candidates for ``[robot] frame`` (in model order, the chain's end last).
    """
    p = Path(path)
    model = _urdf_model(p)
    moving = [f.name for f in model.frames if int(f.parentJoint) != 0]
    if not moving:
        raise RobotError(f"{p}: no joint moves any frame of this URDF (no movable joint)")
    robot = Robot(model, moving[-1], name=p.stem, urdf_path=p.resolve())
    return {
        "robot": p.stem,
        "urdf": str(p),
        "nq": robot.nq,
        "nv": robot.nv,
        "joints": robot.describe_joints(),
        "frames": moving,
    }


def _urdf_model(path: Path) -> Any:
    """Pinocchio's model of the URDF at ``path``; errors say what the file is instead."""
    import xml.etree.ElementTree as ET

    import pinocchio as pin

    if path.is_dir():
        raise RobotError(f"{path}: is a folder, expected a URDF file")
    if not path.is_file():
        raise RobotError(f"{path}: URDF file not found")
    try:
        root = ET.parse(path).getroot()
    except OSError as exc:
        raise RobotError(f"{path}: cannot read the URDF file ({exc.strerror})") from exc
    except ET.ParseError as exc:
        raise RobotError(
            f"{path}: not a URDF file (expected an XML document with a <robot> element; "
            f"the XML is not well-formed: {exc})"
        ) from exc
    if root.tag != "robot":
        raise RobotError(
            f"{path}: not a URDF file (expected an XML document with a <robot> element, "
            f"found <{root.tag}>)"
        )
    try:
        return pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise RobotError(f"{path}: Pinocchio cannot parse this URDF: {_first_line(exc)}") from exc


def _load_urdf(
    path: Path, frame: str, package_dirs: Sequence[str | Path], locked: Sequence[str], name: str
) -> Robot:
    import pinocchio as pin

    model = _urdf_model(path)
    given = [str(Path(p)) for p in package_dirs]
    dirs = given + [d for d in default_package_dirs(path) if d not in given]
    visual = collision = None
    visual_error = None
    try:
        visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL, package_dirs=dirs)
        collision = pin.buildGeomFromUrdf(
            model, str(path), pin.GeometryType.COLLISION, package_dirs=dirs
        )
    except (RuntimeError, ValueError) as exc:
        # kinematics works without meshes; playback draws frames only, and says why
        visual = collision = None
        visual_error = (
            f"{path.name}: its meshes were not found ({_first_line(exc)}); looked in "
            f"{', '.join(dirs)}; give their package's folder with --package-dir"
        )
    if locked:
        model, visual, collision = _reduce(
            model, visual, collision, locked, np.asarray(pin.neutral(model)), name
        )
    return Robot(
        model,
        frame,
        name=name,
        urdf_path=path.resolve(),  # absolute: a spec is read again from other folders
        package_dirs=tuple(dirs),
        visual_model=visual,
        collision_model=collision,
        locked_joints=tuple(locked),
        visual_error=visual_error,
    )


def default_package_dirs(urdf: Path) -> list[str]:
    """Where a URDF's ``package://`` meshes are looked for, as Pinocchio's own loaders would:
    the URDF's folder and four above it, ``ROS_PACKAGE_PATH``, the ``share`` folders of
    ``AMENT_PREFIX_PATH``, and, for ``package://example-robot-data/...``, the installed
    example-robot-data's ``share`` folder."""
    import os

    dirs = [str(p) for p in urdf.resolve().parents][:5]
    dirs += [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    dirs += [
        str(Path(d) / "share")
        for d in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
        if d
    ]
    try:
        names_erd = "package://example-robot-data" in urdf.read_text(errors="replace")
    except OSError:
        names_erd = False
    if names_erd:
        try:
            import example_robot_data as erd

            robots = erd.getModelPath("ur_description/urdf/ur5_robot.urdf")
            dirs.append(_erd_package_dir(Path(robots)))
        except (ImportError, OSError, ValueError):
            pass
    return [d for d in dict.fromkeys(dirs) if Path(d).is_dir()]


def _reduce(
    model: Any, visual: Any, collision: Any, locked: Sequence[str], q_ref: Array, name: str
) -> tuple[Any, Any, Any]:
    import pinocchio as pin

    ids = []
    for jn in locked:
        if not model.existJointName(jn):
            raise RobotError(
                f"robot {name!r}: cannot lock joint {jn!r}; joints: "
                f"{', '.join(list(model.names)[1:])}",
                key="locked_joints",
                value=jn,
            )
        ids.append(model.getJointId(jn))
    if visual is None or collision is None:
        return pin.buildReducedModel(model, ids, q_ref), visual, collision
    reduced, geoms = pin.buildReducedModel(model, [visual, collision], ids, q_ref)
    return reduced, geoms[0], geoms[1]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
