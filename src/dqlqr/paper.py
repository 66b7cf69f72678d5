r"""The paper's Section IV experiment and its Table I.

The COMAU Smart Six starts at ``theta0 = [0, 0, -pi/2, 0, pi/2, 0]`` (0.36 m and 180 degrees
from the reference) and tracks the paper's reference for ``t_f = 3 s``. Five controllers:
DQ-LQR with ``S = 0``, the ``q`` ramp and ``r = 0.1, 0.05, 0.001`` (the table header's ``0.05``;
the text's ``0.01`` is a typo, see ``docs/explanation/paper-gaps.md``), and K and K+FF with
``k = 10``.

The paper prints neither its step nor its "Acc." row's definition. Two readings are offered:

- **The 10 ms reading** (the default, it reproduces all fifteen numbers of Table I within 3%):
  ``tau = 10 ms`` (300 steps), K+FF's feed-forward from the desired pose,
  ``u = -(K e - vec(h_d^* \dot h_d))``, the Riccati equation Eq. (13) solved accurately
  (``rk4``: on this grid it gives the metrics of an adaptive ``lsoda`` solve to 3e-6, five times
  faster; the paper's Euler finite difference puts "Acc." up to 4.2% off at 10 ms), and
  "Acc." the speed variation
  ``tau sum_{k=1}^{N-1} | ||u_k|| - ||u_{k-1}|| |`` (:mod:`dqlqr.metrics`).
- **The first reading, 1 ms** (``step=0.001, feedforward="current"``): 3000 steps, the
  literal ``h^*`` feed-forward of the paper's K+FF formula and the paper's Euler finite
  difference; it matches "Err." and "Vel." within 1.7% but leaves "Acc." 90% off: the speed
  variation is ``tau`` times the total variation of ``||u||``, which barely depends on the
  step, so at 1 ms it is about a tenth of the paper's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from dqlqr import (
    Controller,
    FeedforwardController,
    LQRController,
    PaperTrajectory,
    ProportionalController,
    Robot,
    Trace,
    Weights,
    load_robot,
    plan_many,
    simulate_many,
)
from dqlqr.section4 import FEEDFORWARD, HORIZON, K_GAIN, R_VALUES, STEP, STEP_1MS, THETA0

#: Table I of the paper, by (controller, gain).
TABLE_I: dict[tuple[str, float], dict[str, float]] = {
    ("lqr", 0.1): {"error": 1.134, "velocity": 3.297, "acceleration": 0.028},
    ("lqr", 0.05): {"error": 0.886, "velocity": 3.833, "acceleration": 0.033},
    ("lqr", 0.001): {"error": 0.450, "velocity": 4.857, "acceleration": 0.048},
    ("k", 10.0): {"error": 0.582, "velocity": 5.820, "acceleration": 0.176},
    ("kff", 10.0): {"error": 0.176, "velocity": 5.954, "acceleration": 0.173},
}

#: Which :func:`dqlqr.metrics.metrics` entry each of Table I's rows is.
ROW_METRICS: dict[str, str] = {
    "error": "error",
    "velocity": "velocity",
    "acceleration": "speed_variation",
}

#: What each row is, in words (``reproduce --json``'s ``"row_metrics"``).
ROW_DEFINITIONS: dict[str, str] = {
    "error": "Err.: metrics 'error', tau * sum_{k=0}^{N-1} ||e_k||, the integral of ||e|| dt",
    "velocity": "Vel.: metrics 'velocity', tau * sum_{k=0}^{N-1} ||u_k||, the integral of ||u|| dt",
    "acceleration": (
        "Acc.: metrics 'speed_variation', tau * sum_{k=1}^{N-1} | ||u_k|| - ||u_{k-1}|| | "
        "(MATLAB's sum(abs(diff(norm_u))) * tau, a derivative without its / tau)"
    ),
}

ACCELERATION_NOTE = (
    "Table I's 'Acc.' row is the speed variation tau * sum_k | ||u_k|| - ||u_{k-1}|| |, the step "
    "times the total variation of the speed ||u|| that 'Vel.' integrates, so its scale depends "
    "on the step: at 10 ms it reproduces the paper's, at 1 ms it is about 10 times smaller. The "
    "integral of ||du/dt|| is the separate metric 'command_variation'."
)


def default_solver(step: float) -> str:
    """The Riccati solver of the reading on this grid: the paper's ``"euler"`` finite
    difference at 1 ms and finer (the first reading's; there it gives the metrics of ``"rk4"``
    to 0.14%), ``"rk4"`` on coarser grids (at 10 ms Euler is up to 4.2% off in "Acc.")."""
    return "euler" if step <= STEP_1MS * (1.0 + 1e-9) else "rk4"


@dataclass(frozen=True)
class Case:
    """One column of Table I."""

    controller: str
    gain: float

    @property
    def label(self) -> str:
        """``"LQR r=0.1"``, ``"K k=10"``, ``"K+FF k=10"``."""
        if self.controller == "lqr":
            return f"LQR r={self.gain:g}"
        return f"{'K' if self.controller == 'k' else 'K+FF'} k={self.gain:g}"

    @property
    def slug(self) -> str:
        """A file-name friendly label: ``lqr_r0.1``, ``k_k10``, ``kff_k10``."""
        key = "r" if self.controller == "lqr" else "k"
        return f"{self.controller}_{key}{self.gain:g}"


CASES = tuple(Case("lqr", r) for r in R_VALUES) + (Case("k", K_GAIN), Case("kff", K_GAIN))


def controllers_for(
    cases: tuple[Case, ...],
    *,
    step: float = STEP,
    feedforward: str = FEEDFORWARD,
    solver: str | None = None,
) -> list[Controller]:
    """The controller of each case on the grid of ``step``: the LQR schedules planned together
    (:func:`dqlqr.planner.plan_many`, with ``solver``, default :func:`default_solver`), K as
    ``u = -K e`` and K+FF as ``u = -(K e - vec(x^* dh_d))`` with ``x`` from ``feedforward``
    (``"desired"``: ``h_d``, ``"current"``: ``h``)."""
    solver = default_solver(step) if solver is None else solver
    # the K and K+FF controllers first: a bad ``feedforward`` is refused before any planning
    fixed: dict[Case, Controller] = {
        case: ProportionalController(case.gain)
        if case.controller == "k"
        else FeedforwardController(case.gain, feedforward=feedforward)
        for case in cases
        if case.controller != "lqr"
    }
    lqr = [case for case in cases if case.controller == "lqr"]
    schedules = (
        plan_many(
            PaperTrajectory(),
            [Weights.paper(r=case.gain) for case in lqr],
            horizon=HORIZON,
            step=step,
            solver=solver,
        )
        if lqr
        else []
    )
    planned = dict(zip(lqr, schedules, strict=True))
    return [LQRController(planned[case]) if case in planned else fixed[case] for case in cases]


def run(
    cases: tuple[Case, ...] = CASES,
    *,
    step: float = STEP,
    feedforward: str = FEEDFORWARD,
    solver: str | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    robot: Robot | None = None,
) -> dict[Case, Trace]:
    """Simulate each case of Section IV for ``t_f = 3 s`` on the grid ``t_k = k step``.

    The defaults are the 10 ms reading of the module docstring; ``step=0.001,
    feedforward="current"`` is the first (1 ms) reading. ``progress(label, k, N)`` reports the
    closed loops, which run as one batch (:func:`dqlqr.simulate_many`, what one ``simulate``
    per case gives within 1e-12). ``robot`` is the COMAU Smart Six, loaded here when not given.
    """
    if robot is None:
        robot = load_robot("comau_smart_six")
    controllers = controllers_for(cases, step=step, feedforward=feedforward, solver=solver)
    report = None
    if progress is not None:
        labels = [case.label for case in cases]

        def report(k: int, n: int) -> None:
            for label in labels:
                progress(label, k, n)

    traces = simulate_many(
        robot, THETA0, PaperTrajectory(), controllers, HORIZON, step, progress=report
    )
    return dict(zip(cases, traces, strict=True))


def rows(traces: dict[Case, Trace]) -> list[dict[str, Any]]:
    """Table I rows: our metrics beside the paper's, with relative differences.

    ``error``, ``velocity`` and ``acceleration`` hold Table I's "Err.", "Vel." and "Acc." (the
    metrics of :data:`ROW_METRICS`); ``command_variation`` (the integral of ``||du/dt||``),
    ``final_error`` and ``peak_joint_speed`` come along.
    """
    out = []
    for case, trace in traces.items():
        m = trace.meta["metrics"]
        paper = TABLE_I.get((case.controller, case.gain))
        row: dict[str, Any] = {
            "controller": case.controller,
            "gain": case.gain,
            "label": case.label,
            **{key: m[name] for key, name in ROW_METRICS.items()},
            "command_variation": m["command_variation"],
            "final_error": m["final_error"],
            "peak_joint_speed": m["peak_joint_speed"],
        }
        if paper is not None:
            row["paper"] = dict(paper)
            row["relative_difference"] = {
                key: (row[key] - paper[key]) / paper[key] for key in ROW_METRICS
            }
        out.append(row)
    return out


def reproduce(
    *,
    step: float = STEP,
    feedforward: str = FEEDFORWARD,
    solver: str | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run Section IV and return Table I's rows (the ``rows`` of ``dqlqr reproduce --json``).

    The defaults are the 10 ms reading; ``reproduce(step=0.001, feedforward="current")`` is the
    first (1 ms) reading exactly.
    """
    return rows(run(step=step, feedforward=feedforward, solver=solver, progress=progress))


def format_table(table: list[dict[str, Any]]) -> str:
    """Table I as text: one column per controller, ours / paper / relative difference."""
    head = f"{'':14s}" + "".join(f"{r['label']:>14s}" for r in table)
    lines = [head]
    for key, name in (("error", "Err."), ("velocity", "Vel."), ("acceleration", "Acc.")):
        lines.append(f"{name + ' (ours)':14s}" + "".join(f"{r[key]:14.4f}" for r in table))
        lines.append(
            f"{name + ' (paper)':14s}"
            + "".join(f"{r['paper'][key]:14.3f}" if "paper" in r else f"{'-':>14s}" for r in table)
        )
        lines.append(
            f"{'  difference':14s}"
            + "".join(
                f"{100 * r['relative_difference'][key]:+13.1f}%" if "paper" in r else " " * 14
                for r in table
            )
        )
    return "\n".join(lines)
