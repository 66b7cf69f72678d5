"""Controllers: the control laws (:mod:`.laws`) and the step's pseudo-inverse (:mod:`.pinv`)."""

from dqlqr.control.laws import (
    AffineLaw,
    Command,
    Controller,
    FeedforwardController,
    LQRController,
    ProportionalController,
)
from dqlqr.control.pinv import TASK_RANK, BatchPseudoinverse, Pseudoinverse

__all__ = [
    "TASK_RANK",
    "AffineLaw",
    "BatchPseudoinverse",
    "Command",
    "Controller",
    "FeedforwardController",
    "LQRController",
    "ProportionalController",
    "Pseudoinverse",
]
