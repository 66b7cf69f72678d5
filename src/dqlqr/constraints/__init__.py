"""What the arm may not do: joint limits and obstacles as rows ``A qdot <= c``, and the QP that
keeps the controller's command within them (issue 21).

- :mod:`dqlqr.constraints.obstacles`: :class:`Plane`, :class:`Sphere` (data, signed distances),
  the shapes :class:`Box`, :class:`Capsule`, :class:`Cylinder`, :class:`Mesh` and the arm's
  :class:`SelfCollision` (coal's distances);
- :mod:`dqlqr.constraints.collision`: the arm's collision model (:class:`ArmGeometry`) and the
  rows of pairs of convex geometries (issue 31);
- :mod:`dqlqr.constraints.rows`: one class per kind of row (position, velocity, acceleration,
  obstacles), each returning its rows for a state;
- :mod:`dqlqr.constraints.solve`: the QP and its solver (daqp by default);
- :mod:`dqlqr.constraints.stage`: the stage of the closed loop that applies them.
"""

from dqlqr.constraints.collision import ArmGeometry, CollisionWarning
from dqlqr.constraints.obstacles import (
    KINDS,
    Box,
    Capsule,
    Cylinder,
    Mesh,
    Obstacle,
    Plane,
    SelfCollision,
    Sphere,
    check_start,
    obstacle,
)
from dqlqr.constraints.rows import (
    AccelerationLimit,
    ObstacleRows,
    PositionLimit,
    Rows,
    VelocityLimit,
)
from dqlqr.constraints.solve import DEFAULT_SOLVER, REGULARISATION, QPSolver, installed_solvers
from dqlqr.constraints.stage import ConstraintStage

__all__ = [
    "DEFAULT_SOLVER",
    "KINDS",
    "REGULARISATION",
    "AccelerationLimit",
    "ArmGeometry",
    "Box",
    "Capsule",
    "CollisionWarning",
    "ConstraintStage",
    "Cylinder",
    "Mesh",
    "Obstacle",
    "ObstacleRows",
    "Plane",
    "PositionLimit",
    "QPSolver",
    "Rows",
    "SelfCollision",
    "Sphere",
    "VelocityLimit",
    "check_start",
    "installed_solvers",
    "obstacle",
]
