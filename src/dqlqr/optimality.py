r"""How far from optimal is a run? The nonlinear optimum of the same cost, by Crocoddyl.

The DQ-LQR is the optimum of the cost ``J`` (:mod:`dqlqr.cost`) for the *linearised* error
dynamics; the arm is not linear. :func:`optimality` runs a scenario's controller (LQR, K or
K+FF), then solves the nonlinear problem of :mod:`dqlqr.ocp` (the same ``J`` on the real
kinematics, state ``q``, control ``qdot``) with Crocoddyl's FDDP, warm-started from that run
(``xs = q_k``, ``us = qdot_k``; ``cold=True`` starts from rest at ``q_0`` instead), and compares:

    ``gap = (J_run - J_opt) / J_run``

``J_opt`` is ``J`` of the optimal rollout *without* the regulariser ``tau eps ||qdot||^2`` (the
solver minimises ``J`` plus that term), so both numbers are the same cost. Err. and Vel. of both
are the integrals of ``||e||`` and ``||u||`` with ``u = -N qdot`` the velocity the arm realises
(for the run, not the controller's command of Table I: that one has no counterpart in the
optimum). The optimum ignores joint limits and a posture term.

Crocoddyl is the optional extra ``dqlqr[optimal]``; it is imported only here, when used, and its
absence is a :class:`~dqlqr.errors.MissingExtra` (exit code 2) that says how to install it.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dqlqr import dualquat as dq
from dqlqr import sign
from dqlqr.cost import DEFAULT_EPS, TrackingCost, check_one_coordinate_joints, kinematics
from dqlqr.errors import InputError, MissingExtra

if TYPE_CHECKING:
    from dqlqr.control import Controller
    from dqlqr.loop import Trace
    from dqlqr.scenario import Scenario

Array = NDArray[np.float64]

#: FDDP's iteration budgets: a warm start from a tracking run needs a handful, a cold one
#: hundreds.
MAX_ITERATIONS_WARM = 100
#: FDDP's iteration budget from a cold start (from rest at ``q0``).
MAX_ITERATIONS_COLD = 1000
#: FDDP's stopping threshold on its ``stoppingCriteria()`` (Crocoddyl's default).
TOLERANCE = 1e-9

#: A cost at or below this is zero up to rounding (errors of ``1e-12``, squared): the gap of such
#: a run is 0.
ZERO_COST = 1e-24

INSTALL_HINT = 'pip install "dqlqr[optimal]" (or: pip install crocoddyl)'


def require_crocoddyl() -> Any:
    """Import and return :mod:`crocoddyl`, or raise :class:`MissingExtra` saying how to install."""
    try:
        return importlib.import_module("crocoddyl")
    except ImportError as exc:
        raise MissingExtra(
            f"the optimality study needs Crocoddyl, which is not installed ({exc}); "
            f"install it with: {INSTALL_HINT}"
        ) from None


def check_options(
    *,
    eps: Any = DEFAULT_EPS,
    max_iterations: Any = MAX_ITERATIONS_WARM,
    tolerance: Any = TOLERANCE,
    names: dict[str, str] | None = None,
) -> None:
    """Raise :class:`InputError` unless ``eps >= 0``, ``max_iterations >= 1`` (whole) and
    ``tolerance > 0``, all finite; the message starts with the option's name (``names`` maps
    ``"eps"``, ``"max_iterations"``, ``"tolerance"`` to the caller's spelling, e.g. ``"--eps"``).
    """
    names = names or {}
    checks = (
        ("eps", eps, "a finite number >= 0", _is_real(eps) and eps >= 0),
        (
            "max_iterations",
            max_iterations,
            "a whole number >= 1",
            isinstance(max_iterations, int | np.integer) and max_iterations >= 1,
        ),
        ("tolerance", tolerance, "a finite number > 0", _is_real(tolerance) and tolerance > 0),
    )
    for key, value, expected, ok in checks:
        if not ok:
            raise InputError(f"{names.get(key, key)}: expected {expected}, got {value!r}")


def _is_real(x: Any) -> bool:
    return (
        isinstance(x, int | float | np.integer | np.floating)
        and not isinstance(x, bool)
        and bool(np.isfinite(x))
    )


@dataclass
class Optimality:
    """A run and the nonlinear optimum of its cost.

    Attributes
    ----------
    run, optimum
        The run's trace, and the optimum as a trace on the same grid (``u = -N qdot``; its last
        row has ``qdot = u = 0``: no control is applied at ``t_N``).
    run_cost, optimum_cost
        ``J`` of both (the optimum's without the ``eps`` term).
    iterations, converged, seconds
        FDDP's iterations, whether it met its stopping test, and the solve's wall time (s).
    eps, cold, objective
        The regulariser, whether the solve started cold, and the solver's final objective
        (``J_opt`` plus the ``eps`` term).
    run_only
        What the run had that the optimum's problem has not (``"the dynamic plant"``, ``"joint
        limits"``, ``"the posture term"``): the optimum is always of the kinematic,
        unconstrained problem (joint velocities as the controls, ``qdot`` followed exactly, no
        limits), so with any of these the gap is partly their cost, not the controller's.
    """

    run: Trace
    optimum: Trace
    run_cost: float
    optimum_cost: float
    iterations: int
    converged: bool
    seconds: float
    eps: float
    cold: bool
    objective: float
    run_realised: Trace = field(repr=False)
    run_only: tuple[str, ...] = ()

    #: The problem the optimum solves, as reports name it.
    PROBLEM = "the kinematic, unconstrained problem (qdot as controls, no limits, no plant)"

    @property
    def gap(self) -> float:
        """``(J_run - J_opt) / J_run``; 0 when ``J_run <= ZERO_COST`` (``J >= 0``, so such a
        run is optimal up to rounding, and a ratio of rounding errors would mean nothing)."""
        if self.run_cost <= ZERO_COST:
            return 0.0
        return (self.run_cost - self.optimum_cost) / self.run_cost

    def to_json(self) -> dict[str, Any]:
        """``{"run": {"cost", "error", "velocity"}, "optimum": {"cost", "error", "velocity",
        "iterations", "converged"}, "gap", "seconds"}`` (``dqlqr optimality --json``)."""
        from dqlqr.metrics import metrics

        run_m, opt_m = metrics(self.run_realised), metrics(self.optimum)
        return {
            "run": {
                "cost": self.run_cost,
                "error": run_m["error"],
                "velocity": run_m["velocity"],
            },
            "optimum": {
                "cost": self.optimum_cost,
                "error": opt_m["error"],
                "velocity": opt_m["velocity"],
                "iterations": self.iterations,
                "converged": self.converged,
            },
            "gap": self.gap,
            "seconds": self.seconds,
            "compared": {"optimum": self.PROBLEM, "run_only": list(self.run_only)},
        }

    def plot(self, path: str | Path, *, title: str | None = None) -> Path:
        """Draw the error ``||e(t)||`` and effort ``||u(t)||`` of the run and the optimum."""
        from dqlqr.viz import figures

        ctrl = self.run.meta.get("controller") or {}
        kind = {"lqr": "LQR", "k": "K", "kff": "K+FF"}.get(str(ctrl.get("kind")), "run")
        return figures.plot_error_effort(
            {f"{kind} run": self.run_realised, "optimum (Crocoddyl FDDP)": self.optimum},
            path,
            title=title
            or (
                f"The run and the optimum of the same cost: J = {self.run_cost:.6g} and "
                f"{self.optimum_cost:.6g}, gap {100 * self.gap:.3g}%"
            ),
        )


def optimality(
    scenario: Scenario,
    *,
    controller: Controller | None = None,
    cold: bool = False,
    eps: float = DEFAULT_EPS,
    max_iterations: int | None = None,
    tolerance: float = TOLERANCE,
    progress: Callable[[str, int, int], None] | None = None,
) -> Optimality:
    """Run ``scenario``'s controller and solve the nonlinear problem of the same cost.

    Parameters
    ----------
    scenario
        Robot, start, reference, weights (the cost's ``S``, ``Q(t)``, ``R(t)``), grid, controller.
    controller
        The controller to run (default: the scenario's, planned if LQR).
    cold
        Start FDDP from rest at ``q_0`` (``qdot = 0``) instead of the run.
    eps
        The joint-speed regulariser ``eps >= 0`` (:data:`dqlqr.cost.DEFAULT_EPS`).
    max_iterations
        FDDP's budget (default :data:`MAX_ITERATIONS_WARM`, or :data:`MAX_ITERATIONS_COLD`).
    tolerance
        FDDP's stopping threshold ``th_stop``.
    progress
        Called as ``progress(label, done, total)``: the run (``"simulate"``) and the solver's
        iterations (``"optimise"``).

    Raises
    ------
    MissingExtra
        If Crocoddyl is not installed (before any work).
    InputError
        For ``eps < 0``, a budget < 1, or an arm with ``nq != nv``.
    RunError
        If the run itself fails.
    """
    crocoddyl = require_crocoddyl()
    from dqlqr import ocp

    if max_iterations is None:
        max_iterations = MAX_ITERATIONS_COLD if cold else MAX_ITERATIONS_WARM
    check_options(eps=eps, max_iterations=max_iterations, tolerance=tolerance)
    robot = scenario.robot
    check_one_coordinate_joints(robot)
    sim_progress = None if progress is None else (lambda k, n: progress("simulate", k, n))
    trace = scenario.simulate(controller, progress=sim_progress)
    fk, J = kinematics(robot, trace.q)
    tracking = TrackingCost.for_run(
        trace, scenario.weights, fk, scenario.disturbance, scenario.trajectory,
        scenario.modelled_disturbance,
    )  # fmt: skip
    run_realised = _as_trace(trace, tracking, fk, J, trace.q, trace.qdot, scenario)
    run_realised.meta["controller"] = trace.meta["controller"]
    run_cost = tracking.total(trace.e, run_realised.u)

    problem = ocp.problem(robot, tracking, scenario.q0, eps=eps)
    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = float(tolerance)
    n = tracking.n_steps
    if progress is not None:
        solver.setCallbacks([_ProgressCallback(crocoddyl, progress, max_iterations)])
    if cold:
        xs = [np.array(scenario.q0, dtype=np.float64)] * (n + 1)
        us = [np.zeros(robot.nv)] * n
    else:
        xs, us = list(trace.q), list(trace.qdot[:n])
    if tracking.W is not None:  # the rate law's state [q; u_prev]: the realised u before
        before = np.zeros(8) if tracking.u_start is None else tracking.u_start
        prev = np.vstack((before, run_realised.u[:n])) if not cold else np.zeros((n + 1, 8))
        if cold:
            prev[0] = before
        xs = [np.concatenate((x, p)) for x, p in zip(xs, prev, strict=True)]
    start = time.perf_counter()
    converged = bool(solver.solve(xs, us, max_iterations, not cold))
    seconds = time.perf_counter() - start
    q_opt = np.array(solver.xs)[:, : robot.nq]
    qdot_opt = np.vstack([np.array(solver.us), np.zeros((1, robot.nv))])
    fk_o, J_o = kinematics(robot, q_opt)
    optimum = _as_trace(trace, tracking, fk_o, J_o, q_opt, qdot_opt, scenario)
    optimum.meta["controller"] = {"kind": "optimum", "solver": "FDDP", "eps": eps, "cold": cold}
    return Optimality(
        run=trace,
        optimum=optimum,
        run_cost=run_cost,
        optimum_cost=tracking.total(optimum.e, optimum.u),
        iterations=int(solver.iter),
        converged=converged,
        seconds=seconds,
        eps=float(eps),
        cold=cold,
        objective=float(solver.cost),
        run_realised=run_realised,
        run_only=run_only(scenario),
    )


def run_only(scenario: Scenario) -> tuple[str, ...]:
    """What ``scenario``'s run has that the optimum's problem has not (:class:`Optimality`)."""
    plant = scenario.plant
    parts = (
        (plant is not None, f"the {(plant.describe() if plant else {}).get('kind')} plant"),
        (scenario.limits is not None, "joint limits"),
        (scenario.posture is not None, "the posture term"),
    )
    return tuple(text for present, text in parts if present)


def _as_trace(
    run: Trace,
    tracking: TrackingCost,
    fk: Array,
    J: Array,
    q: Array,
    qdot: Array,
    scenario: Scenario,
) -> Trace:
    """A trace of the joint path ``q``, ``qdot`` on the run's grid with ``u = -N qdot``."""
    from dqlqr.loop import Trace

    M = tracking.M
    h = np.einsum("kij,kj->ki", M, fk)  # vec(h* h_d), so e = 1 - that
    e = dq.ONE - h
    N = M @ J
    u = -np.einsum("kij,kj->ki", N, qdot)
    sigma = np.asarray(np.linalg.svd(N, compute_uv=False)[:, min(N.shape[-1], 6) - 1], float)
    pose = fk
    if scenario.disturbance is not None and not scenario.disturbance.is_zero:
        pose = dq.mul(scenario.disturbance.pose(run.t), fk)
    signs = sign.continuous(pose, run.h)
    keep = ("robot", "trajectory", "disturbance", "step", "horizon", "reference_sign", "scenario")
    meta = {k: run.meta[k] for k in keep if k in run.meta}
    return Trace(
        t=run.t.copy(),
        q=np.asarray(q, dtype=np.float64),
        qdot=np.asarray(qdot, dtype=np.float64),
        h=pose * signs[:, None],
        h_d=run.h_d.copy(),
        e=e,
        u=u,
        sigma_min=sigma,
        meta=meta,
        u_arm=u,
    )


def _ProgressCallback(crocoddyl: Any, progress: Callable[[str, int, int], None], total: int) -> Any:
    """A Crocoddyl callback: after each FDDP iteration, ``progress("optimise", iterations, total)``
    (Crocoddyl calls it once more after the last step, with the final count)."""

    class Callback(crocoddyl.CallbackAbstract):
        def __init__(self) -> None:
            crocoddyl.CallbackAbstract.__init__(self)

        def __call__(self, solver: Any) -> None:
            progress("optimise", int(solver.iter), total)

    return Callback()
