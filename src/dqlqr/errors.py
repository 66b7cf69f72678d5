"""One exception hierarchy for everything dqlqr refuses.

Every error names the input that was wrong and what would have been right. The command line
turns :class:`DqlqrError` subclasses into exit code 2 (bad input) or 1 (a run that failed)
with the message and no traceback.
"""

from __future__ import annotations

from typing import Any


class DqlqrError(Exception):
    """Base class of every error dqlqr raises on purpose.

    Besides its one-line message, an error carries what a caller needs to act on it without
    reading the text: ``key`` (the argument, field or file key that was wrong, e.g. ``"step"``),
    ``value`` (what it was), ``expected`` (what would be right) and ``reason`` (the message
    without its leading ``"key: "``). Build one from the fields with :meth:`about`.
    """

    exit_code = 2

    def __init__(
        self,
        message: str,
        *,
        key: str | None = None,
        value: Any = None,
        expected: str | None = None,
        reason: str | None = None,
    ) -> None:
        super().__init__(message)
        self.key = key
        self.value = value
        self.expected = expected
        self.reason = reason if reason is not None else message

    @classmethod
    def about(
        cls, key: str, reason: str, *, value: Any = None, expected: str | None = None, **extra: Any
    ) -> Any:
        """The error ``"key: reason"`` with its fields (and any ``extra`` attributes set)."""
        err = cls(f"{key}: {reason}", key=key, value=value, expected=expected, reason=reason)
        for name, v in extra.items():
            setattr(err, name, v)
        return err


class InputError(DqlqrError, ValueError):
    """An argument, array or file field has the wrong shape, type or value."""


class RobotError(InputError):
    """A robot could not be loaded: unknown name, missing or invalid URDF, unknown frame."""


class FrameNotFound(RobotError):
    """The requested frame is not in the model; the message lists the frames that exist, and
    so does the field ``frames``."""

    frames: list[str]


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
