r"""Scenarios: one TOML file to the robot, start configuration, reference, weights and grid.

A scenario holds everything a run needs; :func:`load_scenario` reads it from a file, or
builds the built-in ``"paper"`` (the paper's Section IV: the COMAU Smart Six at ``theta0`` on
the paper's reference, LQR with ``r = 0.001``). Every key but ``[robot]`` is optional and
defaults to the paper's value::

    [robot]
    name = "comau_smart_six"      # built-in; or: urdf = "arm.urdf", frame = "tool0",
                                  #   package_dirs = ["..."], locked_joints = ["..."]
    q0 = [0.0, 0.0, -1.5707963267948966, 0.0, 1.5707963267948966, 0.0]
                                  # default: the built-in's home (a URDF robot has none)
    [time]
    horizon = 3.0                 # s
    step = 0.001                  # s, must divide the horizon
    [trajectory]
    kind = "paper"                # "paper" (center, amplitude, orientation_offset, at)
                                  # | "csv" | "npz" (path; header t,x,y,z,qw,qx,qy,qz)
    at = "paper"                  # paper: where the paper has it (the COMAU's workspace), or
                                  #   "start": moved and turned to start at the arm's pose at q0
    sign = "start"                # csv/npz: the first sample on the side of h(q0) ("start")
                                  # or with its first component > 0 ("data")
    [weights]
    s = 0.0                       # a number, 8 numbers (diagonal) or 8x8
    q = [[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]]   # also (t, value) knots
    r = 0.001                     # must be > 0
    rate = 1e-5                   # optional: the rate-penalised LQR, W weighs du/dt (as r: > 0)
    [controller]
    kind = "lqr"                  # "lqr" | "k" | "kff"
    k = 10.0
    solver = "euler"              # "euler" | "rk4" | "lsoda"
    feedforward = "current"       # kff: vec(h* dh_d) ("current", the paper's) or h_d ("desired");
                                  # lqr: true = the feed-forward LQR, u = -(c + d) - R^-1 P e
    window = 0.5                  # lqr, optional: receding horizon, plan over [t, t + window] s
    replan = 0.01                 #   every replan s (default: the step); multiples of the step
    threshold = 0.01              # damped least squares below this smallest singular value of N
    damping = 0.01                #   (0: never), reaching this damping at a singularity
    [disturbance]                 # optional: the base drifts with a known twist (world axes)
    linear = [0.0, 0.0, 0.0]      # m/s
    angular = [0.0, 0.0, 0.0]     # rad/s
    modelled = true               # include it in the plan or not
    [limits]                      # optional (the paper has none): enforce joint limits
    enforce = true                # false: the table is ignored
    method = "qp"                 # the QP of dqlqr.constraints; "scale": scale and stop
    solver = "daqp"               # the QP backend: daqp, quadprog, proxqp or any qpsolvers one
    position_gain = 1.0           # gamma in (0, 1]: qdot_i <= gamma (q_max,i - q_i) / step
    acceleration = [50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
                                  # optional (qp), nv numbers (rad/s^2): |qdot - qdot_prev|
                                  #   <= a tau
    velocity = true               # the URDF's velocity limits, false, or nv numbers (rad/s)
    velocity_scale = 1.0          # a factor > 0 on them
    position = true               # the URDF's position limits; lower, upper (nq numbers)
                                  #   replace them
    [posture]                     # optional, for redundant arms: a null-space posture term
    gain = 1.0                    # 1/s, qdot += (I - N^+ N) gain (q_home - q)
    q_home = [...]                # default: the built-in's home, else q0
    [plant]                       # optional: what the commands drive (dqlqr.loop.plant)
    kind = "kinematic"            # the paper's: joints follow the command exactly; or "dynamic":
                                  #   a rigid-body arm (Pinocchio) behind a joint-velocity loop;
                                  #   or "mujoco": the same loop, the arm's URDF in MuJoCo
    step = 0.0001                 # s, dynamic: the plant's integration step, divides [time] step
    inner = "computed_torque"     # or "pd": the joint-velocity loop
    bandwidth = 200.0             # rad/s, the velocity loop's gain (bandwidth * step < 1)
    torque_limits = true          # clip to the URDF's effort
    latency = 0                   # whole control periods between measuring and applying
    noise = 0.0                   # rad, standard deviation of the measured joint positions
    seed = 0                      # of the noise
    integrator = "euler"          # mujoco: MuJoCo's integrator (euler, implicitfast, implicit,
                                  #   rk4)
    contacts = true               # mujoco: collisions (obstacles, the arm's own links) on
    [[obstacles]]                 # any number (dqlqr.constraints): avoided unless avoid = false
    name = "table"                # for messages and reports (default "obstacle N")
    kind = "plane"                # "plane": point, normal (towards the free side)
    point = [0.0, 0.0, 0.1]       #   | "sphere": center, radius (m)
    normal = [0.0, 0.0, 1.0]
    margin = 0.02                 # m, the distance to keep (>= 0)
    gain = 10.0                   # eta, 1/s: the vector-field inequality's gain
    frames = ["tool0"]            # the arm's spheres: frame origins (default: the tool frame)
    radii = [0.0]                 # their radii, m (default zeros)
    avoid = true                  # false: only in the world (drawn, distances reported)
                                  # shapes (coal): "box" (center, size = full sides,
                                  #   orientation = [w, x, y, z] or [r, p, y]), "capsule" and
                                  #   "cylinder" (center, axis, radius, length), "mesh" (path,
                                  #   center, orientation, scale: the file's convex hull);
                                  #   arm = "collision" (the default with [collisions]: the
                                  #   arm's collision model) or "frames" (frames/radii)
    [collisions]                  # optional: the arm's own links kept apart
    self = true                   # false: their distances reported, not kept
    margin = 0.01                 # m
    gain = 10.0                   # eta, 1/s
    detection = 0.05              # m, >= margin: a pair gets its row closer than this
    srdf = "arm.srdf"             # its disable_collisions pairs left out (default:
                                  #   example-robot-data's for the Panda and the UR5; none:
                                  #   adjacent links and pairs touching at home, warned)
    [ros2]                        # optional, for --arm ros2 (dqlqr.live.ros2)
    joint_states = "/joint_states"   # sensor_msgs/JointState, read by joint name
    command = "/forward_velocity_controller/commands"  # std_msgs/Float64MultiArray, rad/s
    joints = ["joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"]
                                  # the command's joint order (default: the URDF's)
    domain = 0                    # the DDS domain (default: ROS_DOMAIN_ID, else 0)
    stale = 0.1                   # s: a joint state older than this stops the arm
    timeout = 3.0                 # s to wait for the first joint state
    convention = "ros2_control"   # or "sas": DQ Robotics' SmartArmStack topics, <prefix>/get/
    prefix = "/arm1"              #   joint_states and <prefix>/set/target_joint_velocities
    [live]                        # optional: the live loop (dqlqr run, dqlqr.live.run)
    velocity_limits = true        # every command bounded by the URDF's velocity limits; false:
                                  #   sent as computed (the only way to opt out)

Relative paths (``urdf``, ``package_dirs``, ``path``) resolve against the scenario file's
folder. An unknown table or key is an error (with the nearest valid key suggested), never
silently ignored; every error is a :class:`~dqlqr.errors.ScenarioError` (or a subclass) whose
message starts ``<file>: [<table>] <key>:`` and says what was expected.

**Why ``sign = "start"``.** The error ``e = 1 - h* h_d`` differs for ``h_d`` and ``-h_d``, and
a sampled file does not fix the sign of its quaternions. Putting the reference on the side of
the robot's start pose ``h(q0)`` (``h(q0) . h_d(0) >= 0``) makes the controller turn the short
way; with the other sign it would turn a full extra revolution. (The closed loop,
:func:`dqlqr.loop.simulate`, also negates a reference that starts on the far side, so the
two give the same run; the sign still decides the samples, and so the reference hash a
schedule records.)
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.constraints import DEFAULT_SOLVER, Obstacle, QPSolver, check_start, obstacle
from dqlqr.constraints.collision import DEFAULT_DETECTION, DEFAULT_MARGIN, ArmGeometry
from dqlqr.constraints.obstacles import (
    ARMS,
    DEFAULT_GAIN,
    KINDS,
    REQUIRED_KEYS,
    SelfCollision,
)
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import (
    DqlqrError,
    FrameNotFound,
    InputError,
    RobotError,
    ScenarioError,
    TrajectoryError,
)
from dqlqr.grid import time_grid
from dqlqr.limits import METHODS, JointLimits
from dqlqr.live.ros2 import Ros2Settings
from dqlqr.loop.mujoco import INTEGRATORS
from dqlqr.loop.plant import INNER_LOOPS, DynamicPlant
from dqlqr.planner import SOLVERS
from dqlqr.posture import NullspacePosture
from dqlqr.robot import BUILTINS, Robot, load_robot
from dqlqr.scenario.spec import (
    BUILTIN_SCENARIOS,
    CONTROLLERS,
    FEEDFORWARDS,
    KIND_TABLES,
    PAPER_HORIZON,
    PAPER_K,
    PAPER_Q,
    PAPER_R,
    PAPER_STEP,
    PLANTS,
    SCHEMA,
    TRAJECTORIES,
    WEIGHT_FORMS,
    Scenario,
    build_plant,
    choice_of,
    is_number,
    paper_scenario,
    show_value,
    suggest,
)
from dqlqr.trajectory import PaperTrajectory, SampledTrajectory, Trajectory
from dqlqr.weights import Weights

Array = NDArray[np.float64]


def load_scenario(
    name_or_path: str | os.PathLike[str],
    *,
    run_horizon: float | None = None,
    check_gains: bool = True,
) -> Scenario:
    """A scenario from a TOML file, or the built-in ``"paper"``.

    A string with no folder separator and no ``.toml`` suffix is a built-in name; anything
    else is a file path. ``run_horizon``: the horizon the scenario will run with when the
    caller overrides ``[time] horizon`` (``--horizon``); a sampled reference must cover that
    one rather than the file's (apply it with :meth:`Scenario.with_overrides`).
    ``check_gains=False`` leaves the gains' check against the step
    (:meth:`Scenario.check_gains`) to the caller that overrides the step or a gain
    (``with_overrides`` makes it).

    Raises
    ------
    ScenarioError
        Naming the file, the table, the key and what was expected (or a subclass:
        :class:`~dqlqr.errors.RobotError`, :class:`~dqlqr.errors.TrajectoryError`, ... with
        the same form).
    """
    text = os.fspath(name_or_path)
    looks_like_path = (
        isinstance(name_or_path, os.PathLike) or os.sep in text or text.endswith(".toml")
    )
    if not looks_like_path and not Path(text).is_file():
        if text.lower() in BUILTIN_SCENARIOS:  # built-in names match case-insensitively
            return paper_scenario()
        close = difflib.get_close_matches(text.lower(), BUILTIN_SCENARIOS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ScenarioError(
            f"{text}: no such scenario file, and not a built-in scenario{hint}; built-in "
            f"scenarios: {', '.join(BUILTIN_SCENARIOS)}"
        )
    return _Reader(Path(text)).scenario(run_horizon, check_gains=check_gains)


def scenario_data(
    name_or_path: str | os.PathLike[str], *, check: bool = True
) -> tuple[dict[str, Any], Path, str]:
    """A scenario as its TOML tables: ``(data, folder, label)`` for :func:`scenario_from_data`.

    A file's tables as read (unchecked until built); the built-in ``"paper"`` is
    ``{"robot": {"name": "comau_smart_six"}}`` (every other key defaults to the paper's).
    ``folder`` is where relative paths resolve; ``label`` names the scenario in messages.
    ``check=False`` skips the file's own checks (:func:`load_scenario`), for a caller that
    has just loaded it.
    """
    text = os.fspath(name_or_path)
    if text in BUILTIN_SCENARIOS and not Path(text).is_file():
        return {"robot": {"name": "comau_smart_six"}}, Path.cwd(), text
    if check:
        load_scenario(name_or_path)  # the file's own errors first, as load_scenario gives them
    reader = _Reader(Path(text))
    return reader.data, reader.base, reader.label


def scenario_from_data(
    data: dict[str, Any],
    *,
    folder: str | os.PathLike[str],
    label: str,
    path: Path | None = None,
    robot: Robot | None = None,
) -> Scenario:
    """Build a scenario from TOML tables (as :func:`scenario_data` returns, perhaps edited).

    Every check of :func:`load_scenario` applies; messages start with ``label``. ``robot``, if
    given, is used instead of loading ``[robot]`` again (its name, urdf, frame, ... must be
    the ones that loaded it; ``q0`` is still read from ``data``).
    """
    reader = _Reader(Path(folder) / "scenario.toml", data=data, label=label)
    scn = reader.scenario(robot=robot)
    return dataclasses.replace(scn, path=path, name=label)


class _Reader:
    """Reads and checks one scenario file; every error names the file, table and key."""

    def __init__(
        self, path: Path, data: dict[str, Any] | None = None, label: str | None = None
    ) -> None:
        self.path = path
        self.label = str(path) if label is None else label
        self.base = path.parent
        self.data = self._load() if data is None else self._check(data)

    def error(self, where: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.label}: {where}: {message}")

    def _load(self) -> dict[str, Any]:
        p = self.path
        if not p.exists():
            raise ScenarioError(f"{self.label}: scenario file not found")
        if p.is_dir():
            raise ScenarioError(f"{self.label}: is a folder, expected a scenario .toml file")
        try:
            raw = p.read_bytes()
        except OSError as exc:
            raise ScenarioError(
                f"{self.label}: cannot read the scenario file ({exc.strerror or exc})"
            ) from None
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            self._refuse_other_kind()
            raise ScenarioError(
                f"{self.label}: not a TOML text file (not UTF-8 at byte {exc.start})"
            ) from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            self._refuse_other_kind()
            raise ScenarioError(f"{self.label}: not valid TOML: {exc}") from None
        return self._check(data)

    def _check(self, data: dict[str, Any]) -> dict[str, Any]:
        tables = ", ".join(f"[[{t}]]" if t == "obstacles" else f"[{t}]" for t in SCHEMA)
        for key, value in data.items():
            if key not in SCHEMA:
                owner = [t for t, keys in SCHEMA.items() if key in keys]
                if not isinstance(value, dict):
                    hint = f"; did you mean [{owner[0]}] {key}?" if owner else ""
                    raise ScenarioError(
                        f"{self.label}: {key}: unknown top-level key, expected only the tables "
                        f"{tables}{hint}"
                    )
                close = difflib.get_close_matches(key, list(SCHEMA), n=1, cutoff=0.5)
                hint = f"; did you mean [{close[0]}]?" if close else ""
                raise ScenarioError(
                    f"{self.label}: [{key}]: unknown table, expected one of {tables}{hint}"
                )
            if key == "obstacles":
                self._check_obstacles(value)
                continue
            if not isinstance(value, dict):
                raise ScenarioError(
                    f"{self.label}: {key}: expected the table [{key}] (on its own line, then "
                    f"key = value lines), got {key} = {show_value(value)}"
                )
            if key in KIND_TABLES:
                self._check_kind(key, value, f"[{key}]")
                continue
            for sub in value:
                if sub not in SCHEMA[key]:
                    owner = [t for t, keys in SCHEMA.items() if sub in keys and t != key]
                    hint = f"; did you mean [{owner[0]}] {sub}?" if owner else ""
                    raise ScenarioError(
                        f"{self.label}: [{key}] {sub}: unknown key, expected one of "
                        f"{', '.join(SCHEMA[key])}{hint or suggest(sub, SCHEMA[key])}"
                    )
        return data

    def _check_obstacles(self, value: Any) -> None:
        """``[[obstacles]]``: an array of tables, each with the keys of its kind only, and
        names that tell them apart."""
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise ScenarioError(
                f"{self.label}: obstacles: expected [[obstacles]] tables (each on its own "
                f"[[obstacles]] line, then key = value lines), got {show_value(value)}"
            )
        for i, table in enumerate(value):
            label = repr(table["name"]) if isinstance(table.get("name"), str) else str(i + 1)
            self._check_kind("obstacles", table, f"[[obstacles]] {label}")

    def _check_kind(self, table: str, value: dict[str, Any], where: str) -> str:
        """The kind of a table of :data:`KIND_TABLES` (``where`` names it in messages), checked
        first, then every key against that kind: an unknown kind is refused as such, a key of
        another kind names the kinds that have it, any other key is unknown."""
        default, common, own = KIND_TABLES[table]
        kinds = tuple(own)
        names = ", ".join(f'"{k}"' for k in kinds)
        if "kind" not in value and default is None:
            raise ScenarioError(f"{self.label}: {where} kind: missing; expected one of {names}")
        kind = value.get("kind", default)
        if isinstance(kind, str):
            kind = choice_of(kind, kinds)
        if kind not in kinds:
            hint = suggest(kind, kinds) if isinstance(kind, str) else ""
            raise ScenarioError(
                f"{self.label}: {where} kind: expected one of {names}, got {show_value(kind)}{hint}"
            )
        valid = common + own[kind]
        for sub in value:
            if sub in valid:
                continue
            others = [k for k, keys in own.items() if sub in keys]
            if others:
                used = " or ".join(f'"{k}"' for k in others)
                if len(others) > 2:
                    used = ", ".join(f'"{k}"' for k in others[:-1]) + f' or "{others[-1]}"'
                raise ScenarioError(
                    f"{self.label}: {where} {sub}: only used with kind = {used}, this is "
                    f'kind = "{kind}"'
                )
            owner = [t for t, keys in SCHEMA.items() if sub in keys and t != table]
            every = common + tuple(k for keys in own.values() for k in keys)
            hint = f"; did you mean [{owner[0]}] {sub}?" if owner else suggest(sub, every)
            raise ScenarioError(
                f"{self.label}: {where} {sub}: unknown key, expected one of "
                f"{', '.join(valid)}{hint}"
            )
        return kind

    def _refuse_other_kind(self) -> None:
        """Say what the file is when it is clearly not a scenario (a trace, a CSV, ...)."""
        from dqlqr.files import what_is

        kind = what_is(self.path)
        if kind not in ("a binary file", "a text file", "a scenario (TOML)"):
            raise ScenarioError(
                f"{self.label}: is {kind}, not a scenario; expected a scenario .toml file "
                "(see the README's Scenario files)"
            )

    def table(self, name: str) -> dict[str, Any]:
        value = self.data.get(name, {})
        return dict(value) if isinstance(value, dict) else {}

    # ---------------------------------------------------------------- typed values

    def number(
        self,
        table: str,
        key: str,
        value: Any,
        what: str,
        *,
        minimum: float = 0.0,
        strict: bool = True,
    ) -> float:
        ok = is_number(value) and math.isfinite(float(value))
        if ok:
            v = float(value)
            ok = v > minimum if strict else v >= minimum
        if not ok:
            raise self.error(f"[{table}] {key}", f"expected {what}, got {show_value(value)}")
        return float(value)

    def string(self, table: str, key: str, value: Any, choices: tuple[str, ...] = ()) -> str:
        """A string; one of ``choices`` in any case (as robot and scenario names), if given."""
        if not isinstance(value, str):
            want = "one of " + ", ".join(f'"{c}"' for c in choices) if choices else "a string"
            raise self.error(f"[{table}] {key}", f"expected {want}, got {show_value(value)}")
        if choices:
            value = choice_of(value, choices)
        if choices and value not in choices:
            raise self.error(
                f"[{table}] {key}",
                f"expected one of {', '.join(repr(c).replace(chr(39), chr(34)) for c in choices)}"
                f", got {show_value(value)}{suggest(value, choices)}",
            )
        return value

    def vector(self, table: str, key: str, value: Any, n: int | None, what: str) -> Array:
        if (
            not isinstance(value, list)
            or not all(is_number(x) for x in value)
            or (n is not None and len(value) != n)
        ):
            got = show_value(value)
            if isinstance(value, list) and all(is_number(x) for x in value):
                got = f"{len(value)} number{'s' if len(value) != 1 else ''}"
            raise self.error(f"[{table}] {key}", f"expected {what}, got {got}")
        arr = np.array(value, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            bad = [i for i, x in enumerate(arr) if not math.isfinite(x)]
            raise self.error(
                f"[{table}] {key}",
                f"expected {what}, but entr{'ies' if len(bad) > 1 else 'y'} "
                f"{', '.join(map(str, bad))} {'are' if len(bad) > 1 else 'is'} NaN or infinity",
            )
        return arr

    def strings(self, table: str, key: str, value: Any) -> list[str]:
        """A list of strings, each given once (a name twice is a slip, never a meaning)."""
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise self.error(
                f"[{table}] {key}", f"expected a list of strings, got {show_value(value)}"
            )
        twice = next((x for i, x in enumerate(value) if x in value[:i]), None)
        if twice is not None:
            raise self.error(
                f"[{table}] {key}", f'"{twice}" is given twice; expected each name once'
            )
        return list(value)

    def resolve(self, p: str) -> Path:
        path = Path(p).expanduser()
        return path if path.is_absolute() else self.base / path

    # ------------------------------------------------------------------ the tables

    def scenario(
        self,
        run_horizon: float | None = None,
        robot: Robot | None = None,
        check_gains: bool = True,
    ) -> Scenario:
        if "robot" not in self.data:
            raise ScenarioError(
                f"{self.label}: [robot]: missing; expected a [robot] table with "
                f'name = "comau_smart_six" (built-ins: {", ".join(BUILTINS)}) or '
                'urdf = "arm.urdf" and frame = "tool0"'
            )
        robot = self.robot() if robot is None else robot
        q0 = self.q0(robot)
        horizon, step = self.time()
        # with --horizon, Scenario.with_overrides checks the reference against that horizon
        trajectory = self.trajectory(robot, q0, horizon if run_horizon is None else None)
        weights = self.weights()
        ctl = self.table("controller")
        kind = self.string("controller", "kind", ctl.get("kind", "lqr"), CONTROLLERS)
        k = self.number("controller", "k", ctl.get("k", PAPER_K), "a gain > 0")
        solver = self.string("controller", "solver", ctl.get("solver", "euler"), SOLVERS)
        raw_ff = ctl.get("feedforward", "current")
        if isinstance(raw_ff, bool):  # the feed-forward LQR (true) or the paper's (false)
            if kind != "lqr":
                raise self.error(
                    "[controller] feedforward",
                    f'true or false chooses the LQR law (kind = "lqr"), this is kind = "{kind}";'
                    f" expected one of {', '.join(map(repr, FEEDFORWARDS))}",
                )
            weights = weights.replace(feedforward=raw_ff)
            feedforward = "current"
        else:
            feedforward = self.string("controller", "feedforward", raw_ff, FEEDFORWARDS)
        pinv = {
            key: self.number("controller", key, ctl.get(key, 1e-2), "a number >= 0", strict=False)
            for key in ("threshold", "damping")
        }
        receding = self.receding(ctl, kind, solver, step)
        disturbance, modelled = self.disturbance()
        limits = self.limits(robot, q0)
        posture = self.posture(robot, q0)
        obstacles = self.obstacles(robot, q0)
        plant = self.plant(robot, step, obstacles)
        ros2 = self.ros2(robot)
        scn = Scenario(
            robot=robot,
            q0=q0,
            trajectory=trajectory,
            weights=weights,
            horizon=horizon,
            step=step,
            controller_kind=kind,
            k=k,
            solver=solver,
            disturbance=disturbance,
            disturbance_modelled=modelled,
            path=self.path,
            name=self.label,
            feedforward=feedforward,
            limits=limits,
            posture=posture,
            plant=plant,
            window=receding["window"],
            replan=receding["replan"],
            obstacles=obstacles,
            ros2=ros2,
            live_velocity_limits=self.live(),
            **pinv,
        )
        try:
            if check_gains:
                scn.check_gains()
        except DqlqrError as exc:
            table, _, key = (exc.key or "").partition(".")
            raise self.error(f"[{table}] {key}", exc.reason) from None
        return scn

    def receding(
        self, ctl: dict[str, Any], kind: str, solver: str, step: float
    ) -> dict[str, float | None]:
        """``[controller] window`` and ``replan``: seconds > 0, multiples of the step, lqr only."""
        out: dict[str, float | None] = {"window": None, "replan": None}
        for key in ("window", "replan"):
            if key not in ctl:
                continue
            value = self.number("controller", key, ctl[key], "seconds > 0")
            n = round(value / step)
            if n < 1 or abs(n * step - value) > 1e-9 * max(1.0, value):
                raise self.error(
                    f"[controller] {key}",
                    f"expected a whole number of steps of {step:g} s ([time] step), got "
                    f"{show_value(ctl[key])}",
                )
            out[key] = value
        if out["replan"] is not None and out["window"] is None:
            raise self.error(
                "[controller] replan", "only used with a window (add [controller] window = W)"
            )
        if out["window"] is not None:
            if kind != "lqr":
                raise self.error(
                    "[controller] window",
                    f'a receding horizon is an lqr controller, this one is kind = "{kind}"',
                )
            if solver not in ("euler", "rk4"):
                raise self.error(
                    "[controller] window",
                    f'a receding horizon plans its windows with "euler" or "rk4", not "{solver}"',
                )
            replan = out["replan"] if out["replan"] is not None else step
            if replan > out["window"] * (1 + 1e-9):
                raise self.error(
                    "[controller] replan",
                    f"{replan:g} s is longer than the window {out['window']:g} s; expected "
                    "replan <= window",
                )
        return out

    def robot(self) -> Robot:
        t = self.table("robot")
        name, urdf = t.get("name"), t.get("urdf")
        if (name is None) == (urdf is None):
            got = "both" if name is not None else "neither"
            raise self.error(
                "[robot]",
                f'expected either name = "..." (a built-in: {", ".join(BUILTINS)}) or '
                f'urdf = "arm.urdf" with frame = "...", got {got}',
            )
        frame = t.get("frame")
        if frame is not None:
            frame = self.string("robot", "frame", frame)
        if name is not None:
            name = self.string("robot", "name", name)
            for key in ("package_dirs", "locked_joints"):
                if key in t:
                    raise self.error(
                        f"[robot] {key}", "only used with urdf = ..., not with a built-in name"
                    )
            try:
                return load_robot(name, frame=frame)
            except FrameNotFound as exc:
                raise self.error("[robot] frame", str(exc)) from None
            except RobotError as exc:
                raise self.error("[robot] name", str(exc)) from None
        path = self.resolve(self.string("robot", "urdf", urdf))
        dirs = [
            self.resolve(d)
            for d in self.strings("robot", "package_dirs", t.get("package_dirs", []))
        ]
        for given, d in zip(t.get("package_dirs", []), dirs, strict=True):
            if not d.is_dir():
                where = "" if str(d) == given else f" ({d})"
                raise self.error(
                    "[robot] package_dirs",
                    f"{given}: no such folder{where}; expected folders that contain the "
                    "package:// folders the URDF's meshes name",
                )
        locked = self.strings("robot", "locked_joints", t.get("locked_joints", []))
        try:
            return load_robot(urdf=path, frame=frame or "", package_dirs=dirs, locked_joints=locked)
        except FrameNotFound as exc:
            if frame is None:
                raise self.error(
                    "[robot] frame",
                    f"missing; a URDF robot needs its tool frame, one of: {', '.join(exc.frames)}",
                ) from None
            raise self.error("[robot] frame", str(exc)) from None
        except RobotError as exc:
            where = "[robot] locked_joints" if exc.key == "locked_joints" else "[robot] urdf"
            raise self.error(where, str(exc)) from None

    def q0(self, robot: Robot) -> Array:
        """``[robot] q0``: ``nv`` joint angles (one per joint), or the raw ``nq`` coordinates."""
        t = self.table("robot")
        n = robot.nv
        what = f"{n} joint values (rad) for robot {robot.name!r}"
        if robot.nq != robot.nv:
            what = (
                f"{n} joint angles (rad, one per joint) for robot {robot.name!r}, or its "
                f"{robot.nq} configuration coordinates with a (cos, sin) pair per continuous joint"
            )
        if "q0" not in t:
            if robot.home is not None:
                return np.array(robot.home, dtype=np.float64)
            example = "[" + ", ".join(f"{x:g}" for x in np.zeros(robot.nv)) + "]"
            raise self.error(
                "[robot] q0",
                f"missing; robot {robot.name!r} has no home configuration, expected {what}, "
                f"e.g. q0 = {example}",
            )
        raw = t["q0"]
        sizes = {robot.nv, robot.nq}
        size = len(raw) if isinstance(raw, list) and len(raw) in sizes else robot.nv
        values = self.vector("robot", "q0", raw, size, what)
        try:
            return robot.check_q(values, "q0")
        except DqlqrError as exc:
            raise self.error("[robot] q0", exc.reason) from None

    def time(self) -> tuple[float, float]:
        t = self.table("time")
        horizon = self.number(
            "time", "horizon", t.get("horizon", PAPER_HORIZON), "a number of seconds > 0"
        )
        step = self.number("time", "step", t.get("step", PAPER_STEP), "a number of seconds > 0")
        try:
            time_grid(horizon, step)
        except DqlqrError as exc:
            raise self.error("[time] step", exc.reason) from None
        return horizon, step

    def trajectory(self, robot: Robot, q0: Array, horizon: float | None) -> Trajectory:
        t = self.table("trajectory")
        kind = self.string("trajectory", "kind", t.get("kind", "paper"), TRAJECTORIES)
        if kind == "paper":  # each kind's own keys: _check_kind
            args: dict[str, Any] = {}
            if "center" in t:
                args["center"] = self.vector(
                    "trajectory", "center", t["center"], 3, "3 coordinates in metres"
                )
            if "amplitude" in t:
                args["amplitude"] = self.number(
                    "trajectory",
                    "amplitude",
                    t["amplitude"],
                    "a length in metres >= 0",
                    strict=False,
                )
            at = self.string("trajectory", "at", t.get("at", "paper"), ("paper", "start"))
            if at == "start":
                for key in ("center", "orientation_offset"):
                    if key in t:
                        raise self.error(
                            f"[trajectory] {key}",
                            'not used with at = "start" (the reference starts at the arm\'s '
                            'pose at q0); remove it, or place the motion with at = "paper"',
                        )
                amplitude = args.get("amplitude", PaperTrajectory().amplitude)
                return PaperTrajectory.starting_at(robot.pose(q0), amplitude)
            if "orientation_offset" in t:
                args["orientation_offset"] = self.vector(
                    "trajectory",
                    "orientation_offset",
                    t["orientation_offset"],
                    4,
                    "a unit quaternion [w, x, y, z]",
                )
            try:
                return PaperTrajectory(**args)
            except TrajectoryError as exc:
                raise self.error(f"[trajectory] {exc.key}", exc.reason) from None
        if "path" not in t:
            raise self.error(
                "[trajectory] path",
                f'missing; kind = "{kind}" needs path = "ref.{kind}" (columns t,x,y,z,qw,qx,qy,qz)',
            )
        path = self.resolve(self.string("trajectory", "path", t["path"]))
        suffix_kind = "npz" if path.suffix.lower() == ".npz" else "csv"
        if suffix_kind != kind:
            raise self.error(
                "[trajectory] path",
                f'{t["path"]} looks like a .{suffix_kind} file but kind = "{kind}"; '
                f'expected kind = "{suffix_kind}" or a .{kind} file',
            )
        sign = self.string("trajectory", "sign", t.get("sign", "start"), ("start", "data"))
        ref = robot.pose(q0) if sign == "start" else None
        try:
            traj = SampledTrajectory.from_file(path, sign_reference=ref)
        except TrajectoryError as exc:
            raise self.error("[trajectory] path", str(exc)) from None
        duration = float(traj.duration or 0.0)
        if horizon is not None and horizon > duration * (1 + 1e-9) + 1e-12:
            raise self.error(
                "[trajectory] path",
                f"{path} covers [0, {duration:g}] s, shorter than the horizon "
                f"{horizon:g} s ([time] horizon); expected rows up to t >= {horizon:g}",
            )
        return traj

    def weights(self) -> Weights:
        t = self.table("weights")
        specs = {"s": t.get("s", 0.0), "q": t.get("q", PAPER_Q), "r": t.get("r", PAPER_R)}
        if "rate" in t:  # the rate-penalised LQR
            specs["rate"] = t["rate"]
        for key, spec in specs.items():
            form = WEIGHT_FORMS[key]
            if is_number(spec):
                ok = math.isfinite(spec) and (spec > 0 if key in ("r", "rate") else spec >= 0)
            else:
                ok = isinstance(spec, list) and len(spec) > 0
            if not ok:
                raise self.error(f"[weights] {key}", f"expected {form}, got {show_value(spec)}")
        try:
            return Weights(**specs)
        except DqlqrError as exc:
            raise ScenarioError(f"{self.label}: [weights] {exc}") from None

    def disturbance(self) -> tuple[BaseDrift | None, bool]:
        if "disturbance" not in self.data:
            return None, False
        t = self.table("disturbance")
        linear = self.vector(
            "disturbance", "linear", t.get("linear", [0.0, 0.0, 0.0]), 3, "3 numbers in m/s"
        )
        angular = self.vector(
            "disturbance", "angular", t.get("angular", [0.0, 0.0, 0.0]), 3, "3 numbers in rad/s"
        )
        modelled = t.get("modelled", True)
        if not isinstance(modelled, bool):
            raise self.error(
                "[disturbance] modelled", f"expected true or false, got {show_value(modelled)}"
            )
        return BaseDrift(linear, angular), modelled

    def limits(self, robot: Robot, q0: Array) -> JointLimits | None:
        if "limits" not in self.data:
            return None
        t = self.table("limits")
        enforce = t.get("enforce", True)
        if not isinstance(enforce, bool):
            raise self.error(
                "[limits] enforce", f"expected true or false, got {show_value(enforce)}"
            )
        if not enforce:
            return None
        velocity: Any = t.get("velocity", True)
        if not isinstance(velocity, bool):
            velocity = self.vector(
                "limits",
                "velocity",
                velocity,
                robot.nv,
                f"true, false or {robot.nv} numbers (rad/s)",
            )
            if np.any(velocity <= 0):
                raise self.error(
                    "[limits] velocity",
                    f"expected numbers > 0 (rad/s), got {show_value(t['velocity'])}",
                )
        position = t.get("position", True)
        if not isinstance(position, bool):
            raise self.error(
                "[limits] position", f"expected true or false, got {show_value(position)}"
            )
        scale = self.number(
            "limits", "velocity_scale", t.get("velocity_scale", 1.0), "a number > 0"
        )
        bounds: dict[str, Any] = {
            key: self.vector("limits", key, t[key], robot.nq, f"{robot.nq} joint values")
            for key in ("lower", "upper")
            if key in t
        }
        bounds["method"] = self.string("limits", "method", t.get("method", "qp"), METHODS)
        bounds["solver"] = self.qp_solver(t.get("solver", DEFAULT_SOLVER))
        bounds["position_gain"] = self.number(
            "limits", "position_gain", t.get("position_gain", 1.0), "a number in (0, 1]"
        )
        if bounds["position_gain"] > 1.0:
            raise self.error(
                "[limits] position_gain",
                f"expected a number in (0, 1], got {show_value(t['position_gain'])}",
            )
        if "acceleration" in t:
            acc = self.vector(
                "limits",
                "acceleration",
                t["acceleration"],
                robot.nv,
                f"{robot.nv} numbers > 0 (rad/s^2)",
            )
            if np.any(acc <= 0):
                raise self.error(
                    "[limits] acceleration",
                    f"expected {robot.nv} numbers > 0 (rad/s^2), got "
                    f"{show_value(t['acceleration'])}",
                )
            bounds["acceleration"] = acc
        try:
            limits = JointLimits.from_robot(
                robot, velocity=velocity, position=position, velocity_scale=scale, **bounds
            )
            limits.check_start(q0, "q0")
        except DqlqrError as exc:
            where = "[robot] q0" if exc.key == "q0" else "[limits]"
            raise self.error(where, exc.reason) from None
        return limits

    def live(self) -> bool:
        """``[live] velocity_limits``: true (the default) or false, nothing else."""
        value = self.table("live").get("velocity_limits", True)
        if not isinstance(value, bool):
            raise self.error(
                "[live] velocity_limits",
                f"expected true (bound every command by the URDF's velocity limits) or false "
                f"(send the commands as computed), got {show_value(value)}",
            )
        return value

    def collisions(self, robot: Robot) -> SelfCollision | None:
        """``[collisions]``: the arm's collision model (:mod:`dqlqr.constraints.collision`)
        and its self-collision rows (``self = false``: distances reported only), or None."""
        if "collisions" not in self.data:
            return None
        t = self.table("collisions")
        avoid = t.get("self", True)
        if not isinstance(avoid, bool):
            raise self.error(
                "[collisions] self", f"expected true or false, got {show_value(avoid)}"
            )
        margin = self.number(
            "collisions",
            "margin",
            t.get("margin", DEFAULT_MARGIN),
            "a number >= 0 (m)",
            strict=False,
        )
        gain = self.number("collisions", "gain", t.get("gain", DEFAULT_GAIN), "a number > 0 (1/s)")
        detection = self.number(
            "collisions",
            "detection",
            t.get("detection", max(DEFAULT_DETECTION, margin)),
            f"a distance >= the margin {margin:g} m",
            minimum=margin,
            strict=False,
        )
        srdf = None
        if "srdf" in t:
            srdf = self.resolve(self.string("collisions", "srdf", t["srdf"]))
        try:
            arm = ArmGeometry(robot, srdf)
        except DqlqrError as exc:
            where = "[collisions]" if exc.key == "collisions" else f"[collisions] {exc.key}"
            raise self.error(where, exc.reason) from None
        return SelfCollision(
            name="self-collision",
            margin=margin,
            gain=gain,
            detection=detection,
            avoid=avoid,
            srdf=None if srdf is None else str(srdf),
            arm_model=arm,
        )

    def obstacles(self, robot: Robot, q0: Array) -> tuple[Obstacle, ...]:
        """``[[obstacles]]``: planes, spheres and shapes, their arm spheres on frames of
        ``robot`` (default: its tool frame, radius 0) or, for shapes, the arm's collision
        model (the default with ``[collisions]``); and ``[collisions]``' self-collision last.
        A start closer than a margin is refused."""
        out: list[Obstacle] = []
        collisions = self.collisions(robot)
        for i, t in enumerate(self.data.get("obstacles", [])):
            where = f"[[obstacles]] {i + 1}"
            t = dict(t)
            name = t.pop("name", f"obstacle {i + 1}")
            if not isinstance(name, str) or not name:
                raise self.error(f"{where} name", f"expected a string, got {show_value(name)}")
            where = f"[[obstacles]] {name!r}"
            try:
                kind = self.string("obstacles", "kind", t.pop("kind"), KINDS)
                for key in REQUIRED_KEYS[kind]:
                    if key not in t:
                        needs = " and ".join(REQUIRED_KEYS[kind])
                        raise self.error(f"[obstacles] {key}", f"missing; a {kind} needs {needs}")
                fields = self._obstacle_fields(t, robot)
            except ScenarioError as exc:  # name the obstacle, not the array
                raise ScenarioError(str(exc).replace("[obstacles]", where, 1)) from None
            fields.setdefault("frames", (robot.frame,))
            fields.setdefault("gain", DEFAULT_GAIN)
            if kind not in ("plane", "sphere"):  # a shape: coal's, with [collisions]' model
                fields.setdefault("arm", "collision" if collisions is not None else "frames")
                if collisions is not None:
                    fields["arm_model"] = collisions.arm_model
                    fields.setdefault(
                        "detection", max(collisions.detection, fields.get("margin", 0.0))
                    )
                else:
                    fields.setdefault(
                        "detection", max(DEFAULT_DETECTION, fields.get("margin", 0.0))
                    )
                if "path" in fields:
                    fields["path"] = str(self.resolve(fields["path"]))
            try:
                out.append(obstacle(kind, name=name, **fields))
            except DqlqrError as exc:
                raise self.error(f"{where} {exc.key}", exc.reason) from None
        if collisions is not None:
            out.append(collisions)
        try:
            check_start(robot, q0, out)
        except DqlqrError as exc:
            name = getattr(exc, "obstacle", "")
            where = "[collisions] margin" if name == "self-collision" else f"[[obstacles]] {name!r}"
            if exc.key != "q0" and name != "self-collision":  # a field of it, not its start
                where += f" {exc.key}"
            raise self.error(where, exc.reason) from None
        return tuple(out)

    def _obstacle_fields(self, t: dict[str, Any], robot: Robot) -> dict[str, Any]:
        """The typed values of one ``[[obstacles]]`` table (its name and kind taken out)."""
        fields: dict[str, Any] = {}
        for key, value in t.items():
            if key in ("point", "normal", "center", "axis"):
                fields[key] = self.vector("obstacles", key, value, 3, "3 numbers (m)")
            elif key == "size":
                fields[key] = self.vector("obstacles", key, value, 3, "3 side lengths (m)")
            elif key == "orientation":
                fields[key] = self.vector(
                    "obstacles", key, value, None, "a quaternion [w, x, y, z] or [roll, pitch, yaw]"
                )
            elif key in ("length", "scale"):
                fields[key] = self.number("obstacles", key, value, "a number > 0")
            elif key in ("path", "arm"):
                fields[key] = self.string("obstacles", key, value, ARMS if key == "arm" else ())
            elif key in ("margin", "radius"):
                fields[key] = self.number(
                    "obstacles", key, value, "a number >= 0 (m)", strict=False
                )
            elif key == "gain":
                fields[key] = self.number("obstacles", key, value, "a number > 0 (1/s)")
            elif key == "avoid":
                if not isinstance(value, bool):
                    raise self.error(
                        "[obstacles] avoid", f"expected true or false, got {show_value(value)}"
                    )
                fields[key] = value
            elif key == "frames":
                frames = self.strings("obstacles", key, value)
                if not frames:  # no frame is no sphere, not the tool frame's default
                    raise self.error(
                        "[obstacles] frames",
                        f"expected at least one frame name, got []; leave frames out for the "
                        f"tool frame ({robot.frame!r})",
                    )
                fields[key] = tuple(frames)  # each a frame of the arm: check_obstacles
            elif key == "radii":
                n = len(t["frames"]) if isinstance(t.get("frames"), list) and t["frames"] else 1
                what = f"{n} radi{'us' if n == 1 else 'i'} >= 0 (m), one per frame"
                radii = self.vector("obstacles", key, value, n, what)
                fields[key] = tuple(radii.tolist())
        return fields

    def qp_solver(self, value: Any) -> str:
        """``[limits] solver``: a QP backend installed here (checked by making it)."""
        name = self.string("limits", "solver", value)
        try:
            QPSolver(name)
        except DqlqrError as exc:
            raise self.error("[limits] solver", exc.reason) from None
        return name

    def posture(self, robot: Robot, q0: Array) -> NullspacePosture | None:
        if "posture" not in self.data:
            return None
        t = self.table("posture")
        gain = self.number(
            "posture", "gain", t.get("gain", 1.0), "a number >= 0 (1/s)", strict=False
        )
        if "q_home" in t:
            home = self.vector(
                "posture", "q_home", t["q_home"], robot.nq, f"{robot.nq} joint values"
            )
        else:
            home = np.array(robot.home if robot.home is not None else q0, dtype=np.float64)
        return NullspacePosture(home, gain)

    def ros2(self, robot: Robot) -> Ros2Settings | None:
        """``[ros2]``: the ROS 2 arm's topics, joint order, domain and safety (``--arm ros2``);
        None without the table. Checked here, whatever the arm, as every table is."""
        if "ros2" not in self.data:
            return None
        try:
            return Ros2Settings.from_table(self.table("ros2"), robot.joint_names)
        except InputError as exc:
            raise self.error(f"[ros2] {exc.key}", exc.reason) from None

    def plant(
        self, robot: Robot, step: float, obstacles: tuple[Obstacle, ...] = ()
    ) -> DynamicPlant | None:
        t = self.table("plant")
        kind = self.string("plant", "kind", t.pop("kind", "kinematic"), PLANTS)
        if kind == "kinematic":  # each kind's own keys: _check_kind
            return None
        settings: dict[str, Any] = {}
        for key, value in t.items():
            if key == "inner":
                settings[key] = self.string("plant", key, value, INNER_LOOPS)
            elif key == "integrator":
                settings[key] = self.string("plant", key, value, INTEGRATORS)
            elif key in ("torque_limits", "contacts"):
                if not isinstance(value, bool):
                    raise self.error(
                        f"[plant] {key}", f"expected true or false, got {show_value(value)}"
                    )
                settings[key] = value
            elif key in ("latency", "seed"):
                if not (isinstance(value, int) and not isinstance(value, bool)) or value < 0:
                    what = "control periods" if key == "latency" else "a seed"
                    raise self.error(
                        f"[plant] {key}",
                        f"expected a whole number >= 0 ({what}), got {show_value(value)}",
                    )
                settings[key] = value
            else:
                what = {
                    "step": "a plant step in seconds > 0",
                    "bandwidth": "a bandwidth >= 0 in rad/s",
                    "noise": "a standard deviation >= 0 in rad",
                }[key]
                settings[key] = self.number("plant", key, value, what, strict=key == "step")
        try:
            return build_plant(settings, robot, step, kind=kind, obstacles=obstacles)
        except DqlqrError as exc:
            where = "[robot] urdf" if exc.key == "mesh" else f"[plant] {exc.key or 'kind'}"
            raise self.error(where, exc.reason) from None
