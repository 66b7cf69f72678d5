"""The scenario record: everything a run needs (robot, start, reference, weights, grid,
controller, plant, options), its defaults (the paper's), and the objects it builds.

The file format and every key are described in :mod:`dqlqr.scenario.toml`.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr import dualquat as dq
from dqlqr import section4
from dqlqr.constraints import Obstacle
from dqlqr.constraints.obstacles import COMMON_KEYS, KIND_KEYS
from dqlqr.control import (
    Controller,
    FeedforwardController,
    LQRController,
    ProportionalController,
    Pseudoinverse,
)
from dqlqr.cost import cost
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import (
    DqlqrError,
    RunError,
    ScenarioError,
    ScheduleError,
)
from dqlqr.grid import time_grid
from dqlqr.limits import JointLimits
from dqlqr.live.ros2 import KEYS as ROS2_KEYS
from dqlqr.live.ros2 import Ros2Settings
from dqlqr.loop import Trace, simulate_many
from dqlqr.loop.plant import DynamicPlant
from dqlqr.planner import SOLVERS, Schedule, plan
from dqlqr.posture import NullspacePosture
from dqlqr.robot import Robot, load_robot
from dqlqr.trajectory import PaperTrajectory, SampledTrajectory, Trajectory
from dqlqr.weights import Weights, WeightSpec

Array = NDArray[np.float64]


#: The scenarios :func:`load_scenario` knows by name.
BUILTIN_SCENARIOS: tuple[str, ...] = ("paper",)


#: Controller kinds.
CONTROLLERS: tuple[str, ...] = ("lqr", "k", "kff")


#: K+FF's feed-forward variants (``[controller] feedforward``).
FEEDFORWARDS: tuple[str, ...] = ("current", "desired")


#: Trajectory kinds.
TRAJECTORIES: tuple[str, ...] = ("paper", "csv", "npz")


#: Plant kinds.
PLANTS: tuple[str, ...] = ("kinematic", "dynamic", "mujoco")


#: The keys of an ``[[obstacles]]`` table.
OBSTACLE_KEYS: tuple[str, ...] = tuple(
    dict.fromkeys(COMMON_KEYS + tuple(k for ks in KIND_KEYS.values() for k in ks))
)


#: Every table of a scenario file and its keys.
SCHEMA: dict[str, tuple[str, ...]] = {
    "robot": ("name", "urdf", "frame", "package_dirs", "locked_joints", "q0"),
    "time": ("horizon", "step"),
    "trajectory": ("kind", "path", "sign", "center", "amplitude", "orientation_offset", "at"),
    "weights": ("s", "q", "r", "rate"),
    "controller": (
        "kind",
        "k",
        "solver",
        "feedforward",
        "threshold",
        "damping",
        "window",
        "replan",
    ),
    "disturbance": ("linear", "angular", "modelled"),
    "limits": (
        "enforce",
        "method",
        "solver",
        "position_gain",
        "acceleration",
        "velocity",
        "velocity_scale",
        "position",
        "lower",
        "upper",
    ),
    "posture": ("gain", "q_home"),
    "plant": (
        "kind",
        "step",
        "inner",
        "bandwidth",
        "torque_limits",
        "latency",
        "noise",
        "seed",
        "integrator",
        "contacts",
    ),
    # an array of tables, [[obstacles]]: the keys of every kind (each kind checks its own)
    "obstacles": OBSTACLE_KEYS,
    # the arm's collision model and its self-collision (dqlqr.constraints.collision)
    "collisions": ("self", "margin", "gain", "detection", "srdf"),
    "ros2": ROS2_KEYS,
    "live": ("velocity_limits",),
}


#: The tables of :data:`SCHEMA` that are arrays of tables (``[[name]]``, any number of them).
ARRAY_TABLES: frozenset[str] = frozenset({"obstacles"})


PAPER_Q = [list(k) for k in section4.Q_KNOTS]


PAPER_R = section4.R


PAPER_HORIZON = section4.HORIZON


PAPER_STEP = section4.STEP_1MS


PAPER_K = section4.K_GAIN


PAPER_KEYS = ("center", "amplitude", "orientation_offset", "at")


#: ``[plant]`` keys only the mujoco plant has, and those of every plant but the kinematic one.
MUJOCO_ONLY: tuple[str, ...] = ("integrator", "contacts")
DYNAMIC_KEYS: tuple[str, ...] = tuple(
    k for k in SCHEMA["plant"] if k != "kind" and k not in MUJOCO_ONLY
)


#: The tables whose keys depend on their ``kind``: the kind when none is given (None: it must
#: be), the keys of every kind, and each kind's own keys. The reader checks the kind first,
#: then every key against it, from this table alone: a kind added here (or to
#: :data:`dqlqr.constraints.obstacles.KIND_KEYS`) needs no other change to be read.
KIND_TABLES: dict[str, tuple[str | None, tuple[str, ...], dict[str, tuple[str, ...]]]] = {
    "trajectory": (
        "paper",
        ("kind",),
        {"paper": PAPER_KEYS, "csv": ("path", "sign"), "npz": ("path", "sign")},
    ),
    "plant": (
        "kinematic",
        ("kind",),
        {
            "kinematic": (),
            "dynamic": DYNAMIC_KEYS,
            "mujoco": DYNAMIC_KEYS + MUJOCO_ONLY,
        },
    ),
    "obstacles": (None, COMMON_KEYS, KIND_KEYS),
}


WEIGHT_FORMS = {
    "s": "a number >= 0, an 8-vector or an 8x8 matrix",
    "q": "a number >= 0, an 8-vector or (t, value) knots",
    "r": "a number > 0, an 8-vector or (t, value) knots",
    "rate": "a number > 0, an 8-vector, an 8x8 matrix or (t, value) knots",
}


@dataclass(frozen=True, eq=False)
class Scenario:
    """A robot, its start configuration, a reference, weights, a time grid and a controller.

    Attributes
    ----------
    robot, q0
        The arm and its start configuration ``(nq,)`` in rad (or m).
    trajectory
        The reference ``h_d(t)``; covers ``[0, horizon]``.
    weights
        ``S``, ``Q(t)``, ``R(t)`` of Eq. (6).
    horizon, step
        ``t_f`` and ``tau`` in seconds; the grid is ``t_k = k step``.
    controller_kind, k, solver, feedforward
        ``"lqr"``, ``"k"`` or ``"kff"``; the gain of K and K+FF; the Riccati solver of LQR;
        the K+FF feed-forward variant.
    disturbance, disturbance_modelled
        The base drift the robot undergoes (or None), and whether the plan includes it.
    path
        The scenario file, or None for a built-in.
    name
        The file as given, or the built-in's name (used in messages).
    threshold, damping
        The pseudo-inverse's damped least squares (:class:`~dqlqr.control.Pseudoinverse`).
    limits, posture
        Joint limits to enforce and a null-space posture term, or None (the paper's).
    plant
        The dynamic plant the commands drive (:class:`~dqlqr.loop.plant.DynamicPlant`, or its
        MuJoCo sibling :class:`~dqlqr.loop.mujoco.MujocoPlant`), or None for the paper's
        kinematic one.
    window, replan
        LQR only: plan over a window of ``window`` s replanned every ``replan`` s
        (:mod:`dqlqr.planner.receding`), or None (the full horizon, planned once).
    obstacles
        The ``[[obstacles]]`` (:class:`~dqlqr.constraints.Plane`,
        :class:`~dqlqr.constraints.Sphere`),
        their arm spheres resolved (the tool frame by default); none in the paper's.
    ros2
        The ``[ros2]`` table (:class:`~dqlqr.live.ros2.Ros2Settings`) for ``--arm ros2``, or
        None (its defaults).
    live_velocity_limits
        ``[live] velocity_limits``: whether the live loop (:func:`dqlqr.live.run`) bounds every
        command by the URDF's velocity limits (the default); ``False`` only when the file
        says so.
    """

    robot: Robot
    q0: Array
    trajectory: Trajectory
    weights: Weights
    horizon: float
    step: float
    controller_kind: str = "lqr"
    k: float = PAPER_K
    solver: str = "euler"
    disturbance: BaseDrift | None = None
    disturbance_modelled: bool = False
    path: Path | None = None
    name: str = "paper"
    feedforward: str = "current"
    threshold: float = 1e-2
    damping: float = 1e-2
    limits: JointLimits | None = None
    posture: NullspacePosture | None = None
    plant: DynamicPlant | None = None
    window: float | None = None
    replan: float | None = None
    obstacles: tuple[Obstacle, ...] = ()
    ros2: Ros2Settings | None = None
    live_velocity_limits: bool = True

    def __post_init__(self) -> None:
        # q0 as given: nv joint angles or nq coordinates (Robot.check_q); stored as nq
        object.__setattr__(self, "q0", self.robot.check_q(self.q0, "q0"))

    def __repr__(self) -> str:
        ctrl = (
            f"lqr r={self.weights.r.describe()!r} solver={self.solver}"
            if self.controller_kind == "lqr"
            else f"{self.controller_kind} k={self.k:g}"
        )
        return (
            f"Scenario({self.name!r}: robot {self.robot.name!r}, "
            f"{self.trajectory.describe().get('kind')} reference, {ctrl}, "
            f"{self.n_steps} steps of {self.step:g} s)"
        )

    @property
    def modelled_disturbance(self) -> BaseDrift | None:
        """The disturbance the plan includes: :attr:`disturbance` if modelled, else None."""
        return self.disturbance if self.disturbance_modelled else None

    @property
    def n_steps(self) -> int:
        """``N = round(horizon / step)``."""
        return round(self.horizon / self.step)

    def with_overrides(
        self,
        *,
        r: WeightSpec | None = None,
        rate_weight: WeightSpec | None = None,
        feedforward: bool | None = None,
        k: float | None = None,
        horizon: float | None = None,
        step: float | None = None,
        solver: str | None = None,
        controller: str | None = None,
        limits: bool | None = None,
        plant: str | None = None,
        plant_options: dict[str, Any] | None = None,
        robot: str | None = None,
    ) -> Scenario:
        """A copy with some scalars replaced (the command line's ``--r``, ``--k``, ...).

        ``robot`` (a built-in's name) replaces the arm: it starts at its home, and the
        paper's reference is placed there (:meth:`PaperTrajectory.starting_at`, as
        ``[trajectory] at = "start"``); only a scenario on the paper's reference without
        robot-specific tables (``[limits]``, ``[posture]``, ``[plant]``) can change arm.

        Each argument left ``None`` keeps the scenario's value; ``r`` replaces ``R(t)`` (any
        spec of :func:`dqlqr.weights.as_weight`), keeping ``S`` and ``Q(t)`` (and the
        family's ``rate`` and ``feedforward``); ``rate_weight`` sets ``W`` of the
        rate-penalised LQR, ``feedforward`` the feed-forward LQR (both: the LQR family,
        :class:`dqlqr.weights.Weights`). ``limits=True``
        enforces joint limits (the scenario's ``[limits]``, else the URDF's), ``False`` none.
        ``plant`` (``"kinematic"``, ``"dynamic"`` or ``"mujoco"``) and ``plant_options`` (keys of
        ``[plant]`` but ``kind``, over the scenario's) replace the plant; an error about a
        plant option starts with its command-line name (``plant-step``, ``bandwidth``, ...).

        Raises
        ------
        ScenarioError
            Whose message starts with the argument's name, e.g. ``"r: expected ..."``.
        """
        scn = self if robot is None else self.on_robot(robot)
        changes: dict[str, Any] = {}
        if r is not None:
            if is_number(r) and not float(r) > 0:  # type: ignore[arg-type]
                raise ScenarioError(f"r: expected a number > 0 (R = r I8 > 0), got {r!r}")
            try:
                changes["weights"] = scn.weights.replace(r=r)
            except DqlqrError as exc:
                raise ScenarioError(str(exc)) from None
        if rate_weight is not None:
            if is_number(rate_weight) and not float(rate_weight) > 0:  # type: ignore[arg-type]
                raise ScenarioError(
                    f"rate-weight: expected a number > 0 (W = w I8 > 0), got {rate_weight!r}"
                )
            try:
                changes["weights"] = changes.get("weights", scn.weights).replace(rate=rate_weight)
            except DqlqrError as exc:
                raise ScenarioError(f"rate-weight: {exc}") from None
        if feedforward is not None:
            changes["weights"] = changes.get("weights", scn.weights).replace(
                feedforward=bool(feedforward)
            )
        if k is not None:
            if not (is_number(k) and math.isfinite(k) and k > 0):
                raise ScenarioError(f"k: expected a finite gain > 0, got {k!r}")
            changes["k"] = float(k)
        for key, value in (("horizon", horizon), ("step", step)):
            if value is not None:
                if not (is_number(value) and math.isfinite(value) and value > 0):
                    raise ScenarioError(f"{key}: expected a number of seconds > 0, got {value!r}")
                changes[key] = float(value)
        if solver is not None:
            solver = choice_of(solver, SOLVERS)
            if solver not in SOLVERS:
                raise ScenarioError(f"solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
            changes["solver"] = solver
        if controller is not None:
            controller = choice_of(controller, CONTROLLERS)
            if controller not in CONTROLLERS:
                raise ScenarioError(
                    f"controller: expected one of {', '.join(CONTROLLERS)}, got {controller!r}"
                )
            changes["controller_kind"] = controller
        if limits is False:
            changes["limits"] = None
        elif limits and scn.limits is None:
            urdf = JointLimits.from_robot(scn.robot)
            try:
                urdf.check_start(scn.q0, "q0")
            except DqlqrError as exc:
                raise ScenarioError(f"limits: {exc}") from None
            changes["limits"] = urdf
        options = {k: v for k, v in (plant_options or {}).items() if v is not None}
        plant = None if plant is None else choice_of(plant, PLANTS)
        if plant is not None and plant not in PLANTS:
            raise ScenarioError(f"plant: expected one of {', '.join(PLANTS)}, got {plant!r}")
        kind = plant or (scn.plant.kind if scn.plant is not None else "kinematic")
        if "integrator" in options and kind != "mujoco":
            raise ScenarioError("integrator: only used with the mujoco plant (--plant mujoco)")
        if options and kind == "kinematic":
            names = ", ".join(PLANT_OPTIONS.get(k, k) for k in options)
            raise ScenarioError(f"{names}: only used with the dynamic plant (--plant dynamic)")
        if kind == "kinematic":
            changes["plant"] = None
        elif options or step is not None or plant is not None:
            base = dict(scn.plant.settings) if scn.plant is not None else {}
            if kind != "mujoco":
                for key in MUJOCO_ONLY:
                    base.pop(key, None)
            try:
                changes["plant"] = build_plant(
                    {**base, **options},
                    scn.robot,
                    scn.step if step is None else float(step),
                    kind=kind,
                    obstacles=scn.obstacles,
                )
            except DqlqrError as exc:
                # the option of the key at fault if it was given, else one given that made it
                # fail (the control step a plant step no longer divides, say)
                if exc.key in options:
                    name = PLANT_OPTIONS[exc.key]
                elif exc.key == "step" and step is not None:
                    name = "step"
                elif plant is not None or not options:
                    name = "plant"
                else:
                    name = PLANT_OPTIONS[next(iter(options))]
                raise ScenarioError(f"{name}: {exc.reason}") from None
        out = dataclasses.replace(scn, **changes)
        try:
            out.check_gains()
        except DqlqrError as exc:
            raise scn._blame(exc, k=k, step=step, controller=controller) from None
        if horizon is not None or step is not None:
            # the grid's size is the step's doing when it was given; the reference's coverage
            # the horizon's
            key = "step" if step is not None else "horizon"
            try:
                time_grid(out.horizon, out.step)
            except DqlqrError as exc:
                raise ScenarioError(f"{key}: {exc.reason}") from None
            key = "horizon" if horizon is not None else "step"
            duration = out.trajectory.duration
            if duration is not None and out.horizon > duration * (1 + 1e-9) + 1e-12:
                source = getattr(out.trajectory, "source", out.trajectory.describe().get("kind"))
                raise ScenarioError(
                    f"{key}: the reference {source} covers [0, {duration:g}] s, shorter than the "
                    f"horizon {out.horizon:g} s"
                )
        return out

    def _blame(self, exc: DqlqrError, **given: Any) -> ScenarioError:
        """The error of :meth:`check_gains` on this scenario with the options ``given`` (those
        not None) applied, blaming what made the gain fail: the option that set it (``k`` for
        ``controller.k``), else one that made it fail (``controller``, which makes ``k`` read;
        ``step``) if the scenario alone passes, else the scenario's own key."""
        table, _, name = (exc.key or "").partition(".")
        typed = [o for o, v in given.items() if v is not None]
        causes = {"controller.k": ("controller", "step"), "posture.gain": ("step",)}
        if exc.key == "controller.k" and "k" in typed:
            return ScenarioError(f"k: [{table}] {name} = {exc.reason}")
        try:
            self.check_gains()
        except DqlqrError:
            return ScenarioError(f"{self.name}: [{table}] {name}: {exc.reason}", key=exc.key)
        option = next((o for o in causes.get(exc.key or "", ()) if o in typed), typed[0])
        return ScenarioError(f"{option}: [{table}] {name} = {exc.reason}")

    def on_robot(self, name: str) -> Scenario:
        """This scenario on the built-in arm ``name``, from its home, the paper's reference
        placed at its pose there (:meth:`with_overrides`' ``robot``).

        Raises
        ------
        ScenarioError
            ``"robot: ..."``: an unknown arm, one without a home, a sampled reference (it is in
            its own arm's workspace), or robot-specific tables.
        """
        if not isinstance(self.trajectory, PaperTrajectory):
            raise ScenarioError(
                "robot: another arm takes the paper's reference only ([trajectory] kind = "
                '"paper"); a sampled reference lies in the workspace of the arm it was made for'
            )
        for table, present in (("limits", self.limits), ("posture", self.posture)):
            if present is not None:
                raise ScenarioError(
                    f"robot: the scenario's [{table}] is for robot {self.robot.name!r}; drop it "
                    "or write a scenario for the other arm"
                )
        if self.plant is not None:
            raise ScenarioError(
                f"robot: the scenario's [plant] is for robot {self.robot.name!r}; use --plant"
            )
        try:
            arm = load_robot(name)
        except DqlqrError as exc:
            raise ScenarioError(f"robot: {exc.reason}") from None
        if arm.home is None:
            raise ScenarioError(f"robot: {name!r} has no home configuration to start from")
        home = np.array(arm.home, dtype=np.float64)
        trajectory = PaperTrajectory.starting_at(arm.pose(home), self.trajectory.amplitude)
        return dataclasses.replace(self, robot=arm, q0=home, trajectory=trajectory)

    def check_gains(self) -> None:
        """Refuse a gain of the scenario that the sampled loop cannot follow at its step.

        K's and K+FF's ``k`` and the posture gain each make a first-order loop,
        ``e_{k+1} = (1 - step g) e_k``, stable only for ``step g < 2``
        (:data:`~dqlqr.planner.stiffness.CLOSED_LOOP_LIMIT`). (LQR's gain ``R^-1 P`` comes from
        the plan; its run checks it, :meth:`LQRController.check_grid`.)

        Raises
        ------
        InputError
            Whose ``key`` is the scenario key, ``"controller.k"`` or ``"posture.gain"``.
        """
        from dqlqr.errors import InputError
        from dqlqr.planner.stiffness import CLOSED_LOOP_LIMIT

        if self.controller_kind != "lqr" and self.step * self.k >= CLOSED_LOOP_LIMIT:
            raise InputError.about(
                "controller.k",
                f"{self.k:g} 1/s cannot be followed at the step {self.step:g} s: the error is "
                f"multiplied by 1 - step * k = {1 - self.step * self.k:.3g} each step, which "
                f"needs step * k < {CLOSED_LOOP_LIMIT:g}; expected k below "
                f"{CLOSED_LOOP_LIMIT / self.step:.4g} (or a smaller step)",
            )
        if self.posture is not None:
            try:
                self.posture.check_step(self.step)
            except InputError as exc:
                raise InputError.about("posture.gain", exc.reason) from None

    def plan(self) -> Schedule:
        """Solve Eq. (13) for this scenario's reference, weights, grid, solver (and drift)."""
        return plan(
            self.trajectory,
            self.weights,
            horizon=self.horizon,
            step=self.step,
            solver=self.solver,
            disturbance=self.modelled_disturbance,
        )

    def check_schedule(self, schedule: Schedule, *, any_step: bool = False) -> None:
        """Raise :class:`ScheduleError` unless ``schedule`` was planned for this scenario.

        The message says which part differs: step, horizon, reference, weights, disturbance.
        With ``any_step``, a schedule planned on another step of the same horizon passes (the
        controller then plays it between its knots, :mod:`dqlqr.planner.spline`).
        """
        schedule.check_matches(
            self.trajectory,
            self.weights,
            step=schedule.step if any_step else self.step,
            horizon=self.horizon,
            disturbance=self.modelled_disturbance,
        )

    def controller(self, schedule: Schedule | None = None) -> Controller:
        """The scenario's controller; an LQR one plans its schedule unless one is given.

        A given schedule is checked against the scenario (:meth:`check_schedule`; it may be
        planned on another step of the horizon). An LQR controller answers at any time of the
        horizon (:class:`~dqlqr.planner.spline.ScheduleSpline`).
        """
        if self.controller_kind == "lqr" and self.window is not None:
            if schedule is not None:
                raise ScheduleError(
                    "schedule: a receding-horizon controller ([controller] window) plans its "
                    "own windows; it plays no schedule"
                )
            return self.receding_controller()
        if self.controller_kind == "lqr":
            if schedule is None:
                schedule = self.plan()
            else:
                self.check_schedule(schedule, any_step=True)
            return self.lqr_controller(schedule)
        if schedule is not None:
            raise ScheduleError(
                f"schedule: only the lqr controller plays a schedule, this scenario's "
                f"controller is {self.controller_kind!r}"
            )
        if self.controller_kind == "k":
            return ProportionalController(self.k, pinv=self.pseudoinverse())
        return FeedforwardController(
            self.k, feedforward=self.feedforward, pinv=self.pseudoinverse()
        )

    def receding(self) -> dict[str, float] | None:
        """The receding horizon that runs, ``{"window", "replan"}`` in seconds (the window at
        most the horizon, a replan every step unless ``replan`` says otherwise), or None for a
        controller that is not one (no ``[controller] window``, or not LQR)."""
        if self.controller_kind != "lqr" or self.window is None:
            return None
        replan = self.step if self.replan is None else self.replan
        return {"window": min(self.window, self.horizon), "replan": replan}

    def receding_controller(self) -> Controller:
        """The receding-horizon DQ-LQR controller of ``[controller] window`` and ``replan``
        (``replan`` defaults to the step: a replan every period)."""
        from dqlqr.planner.receding import RecedingHorizon, RecedingLQRController

        settings = self.receding()
        assert settings is not None
        receding = RecedingHorizon(
            self.trajectory,
            self.weights,
            window=settings["window"],
            replan=settings["replan"],
            step=self.step,
            horizon=self.horizon,
            solver=self.solver,
            disturbance=self.modelled_disturbance,
        )
        return RecedingLQRController(receding, pinv=self.pseudoinverse())

    def lqr_controller(self, schedule: Schedule) -> LQRController:
        """The LQR controller of this scenario playing ``schedule``, which the caller planned
        for it (not checked: :meth:`controller` checks a schedule it is given), with its spline
        (:class:`dqlqr.planner.spline.ScheduleSpline`) so that it answers at any time."""
        from dqlqr.planner.spline import ScheduleSpline

        spline = ScheduleSpline(schedule, self.trajectory, self.weights, self.modelled_disturbance)
        return LQRController(schedule, pinv=self.pseudoinverse(), spline=spline)

    def pseudoinverse(self) -> Pseudoinverse:
        """The pseudo-inverse of ``N`` with this scenario's threshold and damping."""
        return Pseudoinverse(threshold=self.threshold, damping=self.damping)

    def simulate(self, controller: Controller | None = None, *, progress: Any = None) -> Trace:
        """Run the closed loop with ``controller`` (default :meth:`controller`), as a Trace.

        ``progress(k, N)`` is called every 100 steps. The trace's ``meta["scenario"]`` is
        :attr:`name`, and ``meta["cost"]`` the run's cost ``J`` under this scenario's weights
        (:func:`dqlqr.cost.cost`).

        Raises
        ------
        RunError
            If the closed loop diverges or a metric is not finite (the commands overflowed).
        """
        ctrl = self.controller() if controller is None else controller
        # overflow is reported below, as a failed run, not as numpy warnings on the way
        with np.errstate(over="ignore", invalid="ignore"):
            (trace,) = self.simulate_many(self.q0, [ctrl], progress=progress)
        return self.finish(trace)

    def simulate_many(
        self,
        q0: Array,
        controllers: list[Controller],
        *,
        progress: Any = None,
        errors: str = "raise",
    ) -> list[Any]:
        """Closed-loop runs of this scenario from the starts ``q0`` (``(nq,)`` or one per run)
        with ``controllers``: :func:`dqlqr.loop.simulate_many` given everything of the
        scenario the loop uses (robot, reference, grid, disturbance, limits, posture, plant).

        The one call of the loop for a scenario: :meth:`simulate` and the sweep's batches
        (:mod:`dqlqr.studies.sweep`) both go through it, so a run of a sweep is the run
        ``dqlqr simulate`` makes of the same scenario. The traces are not finished
        (:meth:`finish`).
        """
        return simulate_many(
            self.robot,
            q0,
            self.trajectory,
            controllers,
            horizon=self.horizon,
            step=self.step,
            disturbance=self.disturbance,
            progress=progress,
            limits=self.limits,
            obstacles=self.obstacles,
            posture=self.posture,
            plant=self.plant,
            errors=errors,
        )

    def finish(self, trace: Trace) -> Trace:
        """Complete a closed-loop run of this scenario: refuse it if a metric is not finite
        (:func:`check_finite_metrics`), name the scenario in ``meta["scenario"]`` and record
        its cost ``J`` under this scenario's weights in ``meta["cost"]``.

        :meth:`simulate` calls it; a caller running several runs at once
        (:func:`dqlqr.simulate_many`) calls it on each trace, with each run's scenario.
        """
        check_finite_metrics(trace)
        trace.meta["scenario"] = self.name
        trace.meta["cost"] = cost(
            trace, self.weights, self.robot, self.disturbance, self.trajectory,
            self.modelled_disturbance,
        )  # fmt: skip
        return trace

    def start_alignment(self) -> float:
        """``h(q0) . h_d(0)`` on the rotation parts: < 0 means the controller turns the long way."""
        h0 = self.robot.pose(self.q0)
        if self.disturbance is not None:
            h0 = dq.mul(self.disturbance.pose(0.0), h0)
        hd0, _ = self.trajectory.sample(0.0)
        return float(np.dot(h0[:4], hd0[:4]))

    def gain(self) -> float | list[Any]:
        """The controller's gain as written: ``r`` (its spec) for LQR, ``k`` for K and K+FF."""
        return self.weights.r.describe() if self.controller_kind == "lqr" else self.k

    def memory_needed(self, *, plan_only: bool = False) -> int:
        """An estimate of the peak memory (bytes) of :meth:`simulate` (or :meth:`plan` alone).

        See :mod:`dqlqr.memory`: linear in the number of steps, the trace plus for LQR the
        schedule.
        """
        from dqlqr import memory

        if plan_only:
            return memory.plan_bytes(self.n_steps)
        return memory.run_bytes(
            self.n_steps, self.robot.nq, self.robot.nv, lqr=self.controller_kind == "lqr"
        )

    def check_memory(self, *, plan_only: bool = False) -> None:
        """Refuse (:class:`RunError`, with the estimate) a run that cannot fit in memory."""
        from dqlqr import memory

        what = "planning" if plan_only else "this run"
        memory.check_fits(self.memory_needed(plan_only=plan_only), f"{what} ({self.n_steps} steps)")

    def files(self) -> dict[str, Path]:
        """The files this scenario reads, by what they are: the scenario, its reference, its URDF.

        A command refuses to write an output over any of them
        (:func:`dqlqr.files.check_output_path`).
        """
        out: dict[str, Path] = {}
        if self.path is not None:
            out["the scenario"] = self.path
        source = getattr(self.trajectory, "source", None)
        if isinstance(self.trajectory, SampledTrajectory) and source:
            out["the scenario's reference"] = Path(source)
        if self.robot.urdf_path is not None:
            out["the robot's URDF"] = self.robot.urdf_path
        return out

    def describe(self) -> dict[str, Any]:
        """A JSON-able summary (for ``--json`` outputs and metadata)."""
        return {
            "name": self.name,
            "path": str(self.path) if self.path is not None else None,
            "robot": self.robot.spec(),
            "q0": [float(x) for x in self.q0],
            "trajectory": self.trajectory.describe(),
            "weights": self.weights.describe(),
            "horizon": self.horizon,
            "step": self.step,
            "controller": self.controller_kind,
            "k": self.k,
            "solver": self.solver,
            "disturbance": None if self.disturbance is None else self.disturbance.describe(),
            "disturbance_modelled": self.disturbance_modelled,
            "threshold": self.threshold,
            "damping": self.damping,
            "limits": None if self.limits is None else self.limits.describe(),
            "posture": None if self.posture is None else self.posture.describe(),
            "plant": {"kind": "kinematic"} if self.plant is None else self.plant.describe(),
            "window": self.window,
            "replan": self.replan,
            "obstacles": [o.describe() for o in self.obstacles],
            "ros2": None if self.ros2 is None else self.ros2.describe(),
            "live_velocity_limits": self.live_velocity_limits,
        }


def check_finite_metrics(trace: Trace) -> None:
    """Raise :class:`RunError` if a metric of ``trace.meta["metrics"]`` is not finite.

    A closed loop whose commands overflowed without a non-finite joint velocity ends with
    infinite integrals: that run failed, as one that diverged.
    """
    bad = {k: v for k, v in trace.meta["metrics"].items() if not math.isfinite(v)}
    if bad:
        which = ", ".join(f"{k} = {v}" for k, v in bad.items())
        raise RunError(
            f"the run's metrics are not finite ({which}): the commands overflowed; "
            "check the gains and the weights"
        )


def reported_metrics(trace: Trace) -> dict[str, float]:
    """The numbers ``dqlqr simulate --json`` reports for a run finished by
    :meth:`Scenario.finish`, by the names it reports them under: every metric of
    ``meta["metrics"]`` (:func:`dqlqr.metrics.metrics`, the dynamic plant's among them),
    ``cost``, the counts of its ``limits`` entry as ``limits.<name>``, and with constraints
    (:mod:`dqlqr.constraints`) ``active_steps``, ``infeasible_steps`` and each obstacle's
    ``min_distance[<name>]``; with ``[collisions]`` ``collisions.min_distance`` and
    ``collisions.active_steps`` (the self-collision pairs')."""
    counts = {
        f"limits.{name}": float(value)
        for name, value in trace.meta.get("limits", {}).items()
        if is_number(value)
    }
    out = {**trace.meta["metrics"], "cost": float(trace.meta["cost"]), **counts}
    report = trace.meta.get("constraints")
    if report:
        out["active_steps"] = float(report["active_steps"])
        out["infeasible_steps"] = float(report["infeasible_steps"])
        for obs in report["obstacles"]:
            out[f"min_distance[{obs['name']}]"] = float(obs["min_distance"])
        collisions = report.get("collisions")
        if collisions and collisions.get("min_distance") is not None:
            out["collisions.min_distance"] = float(collisions["min_distance"])
            out["collisions.active_steps"] = float(collisions["active_steps"])
    return out


def paper_scenario() -> Scenario:
    """The paper's Section IV: COMAU at theta0, paper reference, LQR r = 0.001, 3 s at 1 ms."""
    robot = load_robot("comau_smart_six")
    assert robot.home is not None
    return Scenario(
        robot=robot,
        q0=np.array(robot.home, dtype=np.float64),
        trajectory=PaperTrajectory(),
        weights=Weights(s=0.0, q=PAPER_Q, r=PAPER_R),
        horizon=PAPER_HORIZON,
        step=PAPER_STEP,
        name="paper",
    )


#: ``[plant]`` keys as the command line names them (``[time] step`` is ``--step`` there).
PLANT_OPTIONS = {
    "step": "plant-step",
    "inner": "inner",
    "bandwidth": "bandwidth",
    "torque_limits": "torque-limits",
    "latency": "latency",
    "noise": "noise",
    "seed": "seed",
    "integrator": "integrator",
    "contacts": "contacts",
}


def build_plant(
    settings: dict[str, Any],
    robot: Robot,
    step: float,
    kind: str = "dynamic",
    obstacles: tuple[Obstacle, ...] = (),
) -> DynamicPlant:
    """The dynamic plant of ``settings`` (``[plant]``'s keys but ``kind``), checked against
    ``robot`` (inertias, effort limits) and the control step ``step``, before any run;
    ``kind = "mujoco"``: the same in MuJoCo (:class:`~dqlqr.loop.mujoco.MujocoPlant`, whose
    model is compiled here), the ``obstacles`` in its world (the other plants have no world:
    they pass through them).

    Raises
    ------
    InputError
        Whose message starts with the key, e.g. ``"latency: expected ..."``; ``"kind: ..."``
        for a robot without the inertias a dynamic plant needs.
    """
    from dqlqr.errors import InputError

    if kind == "mujoco":
        from dqlqr.loop.mujoco import MujocoPlant

        plant: DynamicPlant = MujocoPlant(**settings, obstacles=obstacles)
    else:
        plant = DynamicPlant(**settings)
    plant.substeps(step)
    try:
        plant.check_robot(robot)
    except InputError as exc:
        if exc.key in ("torque_limits", "mesh"):
            raise
        raise InputError.about("kind", str(exc)) from None
    return plant


def choice_of(value: str, choices: tuple[str, ...]) -> str:
    """``value`` as the choice it names in any case (``"LQR"`` is ``"lqr"``), else as is."""
    folded = {c.casefold(): c for c in choices}
    return folded.get(value.casefold(), value)


def is_number(x: object) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(
        x, bool | np.bool_
    )


def show_value(value: Any) -> str:
    """A value as TOML would write it (strings in double quotes, lists in brackets)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table {" + ", ".join(value) + "}"
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def suggest(key: str, valid: tuple[str, ...] | list[str]) -> str:
    close = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.5)
    return f'; did you mean "{close[0]}"?' if close else ""
