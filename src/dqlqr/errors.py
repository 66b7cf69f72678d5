"""One exception hierarchy for everything dqlqr refuses.

Every error names the input that was wrong and what would have been right. The command line
turns :class:`DqlqrError` subclasses into exit code 2 (bad input) or 1 (a run that failed)
with the message and no traceback.
"""

from __future__ import annotations


class DqlqrError(Exception):
    """Base class of every error dqlqr raises on purpose."""

    exit_code = 2


class InputError(DqlqrError, ValueError):
    """An argument, array or file field has the wrong shape, type or value."""


class RobotError(InputError):
    """A robot could not be loaded: unknown name, missing or invalid URDF, unknown frame."""


class FrameNotFound(RobotError):
    """The requested frame is not in the model; the message lists the frames that exist."""


class ScenarioError(InputError):
    """A scenario file is malformed, has an unknown key, or a value of the wrong type."""


class TrajectoryError(InputError):
    """A reference trajectory is malformed (times, quaternions, coverage of the horizon)."""


class WeightsError(InputError):
    """A weight is not symmetric, not (semi-)definite, not finite, or its knots are out of order."""


class ScheduleError(InputError):
    """A schedule file is corrupted, or does not match the scenario or the grid it is used with."""


class RunError(DqlqrError, RuntimeError):
    """A computation that started from valid input failed (diverged, produced NaN, ...)."""

    exit_code = 1


class MissingExtra(DqlqrError):
    """An optional dependency (an extra such as ``dqlqr[optimal]``) is not installed; the
    message says what to install."""
