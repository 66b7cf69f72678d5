"""The closed loop: the batched loop (:mod:`.batch`), what it drives (:mod:`.plant`) and the
record of a run (:mod:`.trace`)."""

from dqlqr.loop.batch import limits_report, simulate, simulate_many
from dqlqr.loop.plant import DynamicPlant, KinematicPlant, Plant
from dqlqr.loop.trace import Trace

__all__ = [
    "DynamicPlant",
    "KinematicPlant",
    "Plant",
    "Trace",
    "limits_report",
    "simulate",
    "simulate_many",
]
