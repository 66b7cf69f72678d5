"""A sweep's plan and its batches: the checked definition (:class:`Study`), the runs cut into
batches (:class:`Batch` of :class:`RunSpec`), and one batch run (:func:`run_batch`) into
:class:`RunResult` rows.

:mod:`dqlqr.studies.sweep` builds a study and runs its batches here, in this process, or on Dask
workers through :mod:`dqlqr.studies.cluster`; :mod:`dqlqr.studies.results` keeps the rows. This
module imports neither, so the three depend on it and not on each other.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Container
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import DqlqrError
from dqlqr.studies.axes import Axis, format_value

Array = NDArray[np.float64]

#: Results-file format (recorded in the ``.sweep.json`` beside it).
SWEEP_FORMAT = 1
#: The per-run fields of a :class:`~dqlqr.scenario.Scenario` (the rest is the group's).
RUN_FIELDS = (
    "weights",
    "controller_kind",
    "k",
    "solver",
    "feedforward",
    "threshold",
    "damping",
    "disturbance_modelled",
)
_GROUP_SKIP = {"name", "path", "q0", "weights", "controller", "k", "solver"} | {
    "threshold",
    "damping",
    "disturbance_modelled",
}

# ---------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch: its index, start configuration and per-run scenario fields."""

    run: int
    q0: Array
    settings: dict[str, Any]


@dataclass(frozen=True)
class Batch:
    """Runs of one group: ``scenario`` gives the robot, grid, reference, disturbance, limits
    and posture; each run replaces :data:`RUN_FIELDS` and ``q0``."""

    scenario: Any
    runs: tuple[RunSpec, ...]


@dataclass(frozen=True)
class RunResult:
    """A run's metrics (empty when it failed) and its status (``"ok"`` or the reason)."""

    run: int
    metrics: dict[str, float]
    status: str


@dataclass
class Study:
    """A checked sweep definition: every grid point's scenario, its runs and their cells."""

    name: str
    axes: list[Axis]
    starts: int
    spread: float
    seed: int
    base: Any
    points: list[dict[str, Any]] = field(default_factory=list)
    scenarios: list[Any] = field(default_factory=list)
    start_q: list[Array] = field(default_factory=list)

    @property
    def n_runs(self) -> int:
        """``points * (starts + 1)``."""
        return len(self.points) * (self.starts + 1)

    def key_cells(self, run: int) -> list[str]:
        """The swept keys' cells of ``run`` and its start index, as the CSV writes them."""
        point, start = divmod(run, self.starts + 1)
        values = self.points[point]
        return [format_value(values[a.key]) for a in self.axes] + [str(start)]

    def identity(self) -> dict[str, Any]:
        """What makes a sweep this sweep (stored beside the results file)."""
        from dqlqr.version import __version__

        return {
            "format": SWEEP_FORMAT,
            "dqlqr": __version__,
            "scenario": self.base.describe(),
            "over": [[a.key, [format_value(v) for v in a.values]] for a in self.axes],
            "starts": self.starts,
            "spread": self.spread,
            "seed": self.seed,
            "runs": self.n_runs,
        }

    def digest(self) -> str:
        """A hash of :meth:`identity`."""
        text = json.dumps(self.identity(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def batches(self, batch_size: int, skip: Container[int] = ()) -> list[Batch]:
        """The sweep's batches: its runs grouped by robot and grid, cut in run order within a
        group into batches of ``batch_size``; those whose runs are all in ``skip`` left out.

        The cut depends on the sweep and ``batch_size`` only (not on what ``skip`` holds), so a
        resumed sweep runs the same batches (a run's bits do not depend on its batch mates
        anyway: a lone run is run beside a copy of itself, see ``_simulate``).
        """
        groups: dict[str, list[int]] = {}
        keys = [_group_key(s) for s in self.scenarios]
        for run in range(self.n_runs):
            groups.setdefault(keys[run // (self.starts + 1)], []).append(run)
        out = []
        for members in groups.values():
            for i in range(0, len(members), batch_size):
                chunk = members[i : i + batch_size]
                if all(r in skip for r in chunk):
                    continue
                first = self.scenarios[chunk[0] // (self.starts + 1)]
                out.append(Batch(first, tuple(self._run_spec(r) for r in chunk)))
        return out

    def _run_spec(self, run: int) -> RunSpec:
        point, start = divmod(run, self.starts + 1)
        scn = self.scenarios[point]
        settings = {name: getattr(scn, name) for name in RUN_FIELDS}
        return RunSpec(run, self.start_q[point][start], settings)


def _group_key(scn: Any) -> str:
    desc = {k: v for k, v in scn.describe().items() if k not in _GROUP_SKIP}
    return json.dumps(desc, sort_keys=True, default=str) + f"#{id(scn.robot)}"


# --------------------------------------------------------------------- one batch


def run_batch(batch: Batch) -> list[RunResult]:
    """Plan and simulate the runs of one batch; failures become results with their reason.

    The LQR runs sharing a solver (and modelled disturbance) are planned by one
    :func:`dqlqr.plan_many`; every run goes through one :func:`dqlqr.simulate_many`. Should
    either refuse the batch as a whole, its runs are tried one by one, so each failure is
    the failing run's own.
    """
    # overflow is reported as failed runs, not as numpy warnings on the way
    with np.errstate(over="ignore", invalid="ignore"):
        return _run_batch(batch)


def _run_batch(batch: Batch) -> list[RunResult]:
    from dqlqr.control import LQRController
    from dqlqr.planner import plan_many
    from dqlqr.scenario import reported_metrics

    base = batch.scenario
    scns = [dataclasses.replace(base, **r.settings) for r in batch.runs]
    status: dict[int, str] = {}
    controllers: dict[int, Any] = {}
    plans: dict[str, list[int]] = {}
    for i, s in enumerate(scns):
        if s.controller_kind == "lqr":
            dist = s.modelled_disturbance
            key = json.dumps([s.solver, None if dist is None else dist.describe()])
            plans.setdefault(key, []).append(i)
        else:
            try:
                controllers[i] = s.controller()
            except DqlqrError as exc:
                status[i] = one_line(str(exc))
    for idx in plans.values():
        s0 = scns[idx[0]]
        schedules: list[Any]
        try:
            schedules = plan_many(
                base.trajectory,
                [scns[i].weights for i in idx],
                base.horizon,
                base.step,
                s0.solver,
                s0.modelled_disturbance,
            )
        except DqlqrError:
            schedules = []
            for i in idx:
                try:
                    schedules.append(scns[i].plan())
                except DqlqrError as exc:
                    schedules.append(None)
                    status[i] = one_line(str(exc))
        for i, schedule in zip(idx, schedules, strict=True):
            if schedule is not None:
                controllers[i] = LQRController(schedule, pinv=scns[i].pseudoinverse())
    live = sorted(controllers)
    traces = dict(zip(live, _simulate(base, batch, live, controllers), strict=True))
    out = []
    for i, spec in enumerate(batch.runs):
        trace = traces.get(i)
        if isinstance(trace, DqlqrError):
            status[i] = one_line(str(trace))
        elif trace is not None:
            try:
                scns[i].finish(trace)
            except DqlqrError as exc:
                status[i] = one_line(str(exc))
        if i in status or trace is None:
            out.append(RunResult(spec.run, {}, status[i]))
        else:
            out.append(RunResult(spec.run, reported_metrics(trace), "ok"))
    return out


def _simulate(base: Any, batch: Batch, live: list[int], controllers: dict[int, Any]) -> list[Any]:
    from dqlqr.loop import simulate_many

    def many(idx: list[int]) -> list[Any]:
        # a batch of one rounds differently from batches of two and more (it takes the
        # single-system calls): a lone run runs beside a copy of itself, so that its row has the
        # same bits whatever the batch size
        runs = idx if len(idx) > 1 else idx * 2
        return simulate_many(
            base.robot,
            np.array([batch.runs[i].q0 for i in runs]),
            base.trajectory,
            [controllers[i] for i in runs],
            base.horizon,
            base.step,
            disturbance=base.disturbance,
            limits=base.limits,
            posture=base.posture,
            errors="return",
        )[: len(idx)]

    if not live:
        return []
    try:
        return many(live)
    except DqlqrError:
        out: list[Any] = []
        for i in live:
            try:
                out.extend(many([i]))
            except DqlqrError as exc:
                out.append(exc)
        return out


def one_line(text: str) -> str:
    """``text`` on one line (a status cell)."""
    return " ".join(text.split())
