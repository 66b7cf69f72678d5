"""The paper's Section IV experiment and its Table I.

The COMAU Smart Six starts at ``theta0 = [0, 0, -pi/2, 0, pi/2, 0]`` (0.36 m and 180 degrees
from the reference) and tracks the paper's reference for ``t_f = 3 s`` at ``tau = 1 ms``.
Five controllers: DQ-LQR with ``S = 0``, the ``q`` ramp and ``r = 0.1, 0.05, 0.001`` (the
table header's ``0.05``; the text's ``0.01`` is a typo, see ``shared/notes``), and K and K+FF
with ``k = 10``. Settings the paper does not print are those of the reading notes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from dqlqr.control import Controller, FeedforwardController, LQRController, ProportionalController
from dqlqr.lqr import plan, plan_many
from dqlqr.robot import Robot, load_robot
from dqlqr.simulate import Trace, simulate_many
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights

#: The start configuration of Section IV (rad).
THETA0 = (0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0)
HORIZON = 3.0
STEP = 0.001
K_GAIN = 10.0
R_VALUES = (0.1, 0.05, 0.001)

#: Table I of the paper, by (controller, gain).
TABLE_I: dict[tuple[str, float], dict[str, float]] = {
    ("lqr", 0.1): {"error": 1.134, "velocity": 3.297, "acceleration": 0.028},
    ("lqr", 0.05): {"error": 0.886, "velocity": 3.833, "acceleration": 0.033},
    ("lqr", 0.001): {"error": 0.450, "velocity": 4.857, "acceleration": 0.048},
    ("k", 10.0): {"error": 0.582, "velocity": 5.820, "acceleration": 0.176},
    ("kff", 10.0): {"error": 0.176, "velocity": 5.954, "acceleration": 0.173},
}

ACCELERATION_NOTE = (
    "The paper does not define Table I's 'Acc.' row and no natural reading reproduces its "
    "scale; 'acceleration' here is the integral of ||du/dt|| (including the jump from rest at "
    "t = 0). Compare its order across controllers, not its values."
)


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


def controller_for(case: Case, solver: str = "euler") -> Controller:
    """The controller of a Table I column (an LQR plans its schedule first)."""
    if case.controller == "lqr":
        schedule = plan(
            PaperTrajectory(), Weights.paper(r=case.gain), horizon=HORIZON, step=STEP, solver=solver
        )
        return LQRController(schedule)
    if case.controller == "k":
        return ProportionalController(case.gain)
    return FeedforwardController(case.gain, feedforward="current")


def controllers_for(cases: tuple[Case, ...], solver: str = "euler") -> list[Controller]:
    """:func:`controller_for` of each case, the LQR schedules planned together (``plan_many``)."""
    lqr = [case for case in cases if case.controller == "lqr"]
    schedules = (
        plan_many(
            PaperTrajectory(),
            [Weights.paper(r=case.gain) for case in lqr],
            horizon=HORIZON,
            step=STEP,
            solver=solver,
        )
        if lqr
        else []
    )
    planned = dict(zip(lqr, schedules, strict=True))
    return [
        LQRController(planned[case]) if case in planned else controller_for(case, solver)
        for case in cases
    ]


def run(
    cases: tuple[Case, ...] = CASES,
    *,
    solver: str = "euler",
    progress: Callable[[str, int, int], None] | None = None,
    robot: Robot | None = None,
) -> dict[Case, Trace]:
    """Simulate each case of Section IV; ``progress(label, k, N)`` reports the closed loops.

    The closed loops run as one batch (:func:`dqlqr.simulate.simulate_many`), which gives what
    one ``simulate`` per case gives (within 1e-12). ``robot`` is the COMAU Smart Six, loaded
    here when not given.
    """
    if robot is None:
        robot = load_robot("comau_smart_six")
    controllers = controllers_for(cases, solver)
    report = None
    if progress is not None:
        labels = [case.label for case in cases]

        def report(k: int, n: int) -> None:
            for label in labels:
                progress(label, k, n)

    traces = simulate_many(
        robot, THETA0, PaperTrajectory(), controllers, HORIZON, STEP, progress=report
    )
    return dict(zip(cases, traces, strict=True))


def rows(traces: dict[Case, Trace]) -> list[dict[str, Any]]:
    """Table I rows: our metrics beside the paper's, with relative differences."""
    out = []
    for case, trace in traces.items():
        m = trace.meta["metrics"]
        paper = TABLE_I.get((case.controller, case.gain))
        row: dict[str, Any] = {
            "controller": case.controller,
            "gain": case.gain,
            "label": case.label,
            "error": m["error"],
            "velocity": m["velocity"],
            "acceleration": m["acceleration"],
            "final_error": m["final_error"],
            "peak_joint_speed": m["peak_joint_speed"],
        }
        if paper is not None:
            row["paper"] = dict(paper)
            row["relative_difference"] = {
                key: (m[key] - paper[key]) / paper[key] for key in ("error", "velocity")
            }
        out.append(row)
    return out


def reproduce(
    *, solver: str = "euler", progress: Callable[[str, int, int], None] | None = None
) -> list[dict[str, Any]]:
    """Run Section IV and return Table I's rows (the ``rows`` of ``dqlqr reproduce --json``)."""
    return rows(run(solver=solver, progress=progress))


def format_table(table: list[dict[str, Any]]) -> str:
    """Table I as text: one column per controller, ours / paper / relative difference."""
    head = f"{'':14s}" + "".join(f"{r['label']:>14s}" for r in table)
    lines = [head]
    for key, name in (("error", "Err."), ("velocity", "Vel."), ("acceleration", "Acc.")):
        lines.append(f"{name + ' (ours)':14s}" + "".join(f"{r[key]:14.3f}" for r in table))
        lines.append(
            f"{name + ' (paper)':14s}"
            + "".join(f"{r['paper'][key]:14.3f}" if "paper" in r else f"{'-':>14s}" for r in table)
        )
        if key != "acceleration":
            lines.append(
                f"{'  difference':14s}"
                + "".join(
                    f"{100 * r['relative_difference'][key]:+13.1f}%" if "paper" in r else " " * 14
                    for r in table
                )
            )
    return "\n".join(lines)
