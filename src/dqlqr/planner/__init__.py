"""The DQ-LQR planner: error dynamics (:mod:`.dynamics`), the Riccati solvers (:mod:`.solvers`),
their step limits (:mod:`.stiffness`) and the schedule they produce (:mod:`.schedule`).

The planner needs only the trajectory and the weights, never the robot: a schedule is computed
once, before the robot moves, and can be reused across robots.
"""

from dqlqr.planner.dynamics import ModelledDisturbance, error_dynamics, riccati_rhs
from dqlqr.planner.schedule import (
    FORMAT_VERSION,
    Schedule,
    disturbance_hash,
    reference_hash,
    weights_hash,
)
from dqlqr.planner.solvers import SOLVERS, plan, plan_many, single_blas_thread

__all__ = [
    "FORMAT_VERSION",
    "SOLVERS",
    "ModelledDisturbance",
    "Schedule",
    "disturbance_hash",
    "error_dynamics",
    "plan",
    "plan_many",
    "reference_hash",
    "riccati_rhs",
    "single_blas_thread",
    "weights_hash",
]
