"""What the arm may not do: joint limits and obstacles as rows ``A qdot <= c``, and the QP that
keeps the controller's command within them (issue 21).

- :mod:`dqlqr.constraints.obstacles`: :class:`Plane`, :class:`Sphere` (data, signed distances).
"""

from dqlqr.constraints.obstacles import KINDS, Obstacle, Plane, Sphere, check_start, obstacle

__all__ = ["KINDS", "Obstacle", "Plane", "Sphere", "check_start", "obstacle"]
