r"""Sweeps: many runs of one scenario over a grid of keys and start configurations.

A sweep is the product grid of its axes (``weights.r = log:1e-4:1:50``, ``controller.kind =
lqr,k,kff``, ...) times ``starts + 1`` start configurations per grid point. A key a run's
controller does not use (``weights.*``, ``controller.solver`` and ``disturbance.modelled`` for
K and K+FF; ``controller.k`` for LQR; ``controller.feedforward`` but for K+FF) does not
multiply that controller's runs: it is left empty in its row. The runs are numbered
``run = point * (starts + 1) + start``, in the order of the grid (the first axis varying
slowest); start 0 is the scenario's ``q0`` itself, start ``j >= 1`` is

    ``q_j = lo + u_j (hi - lo)``,  ``lo = max(q0 - spread, q_min)``,
    ``hi = min(q0 + spread, q_max)``,

with ``u_j`` uniform on ``[0, 1]^nq`` from ``numpy.random.default_rng(seed)`` (the same
``u_j`` at every grid point), so the starts are uniform within ``+-spread`` of ``q0`` and
inside the joint limits.

Runs of one robot on one time grid (same reference, disturbance, limits, posture) form a
group; each group is cut into batches of ``batch_size`` runs, and a batch is one call of
:func:`dqlqr.simulate_many` (``errors="return"``) after one :func:`dqlqr.plan_many` for its
LQR runs (per solver). A run that cannot be planned, is refused or diverges is a row whose
``status`` says why; the sweep goes on.

The results file is CSV, one row per run, columns ``run``, the swept keys as given, ``start``,
every metric of :func:`dqlqr.metrics.metrics` under its name (the ones ``dqlqr simulate
--json`` reports), and ``status``. Floats are written with ``repr`` (they read back to the same
bits), and a run gives the same bits whatever runs share its batch (the batched loop's
arithmetic is row by row the same for any batch), so the file is the same bit for bit whatever
the batch size and wherever and in whatever order the batches ran (one process, a local
cluster, a scheduler, interrupted and resumed). The file is rewritten, atomically, after each
completed batch; beside it ``<file>.sweep.json`` records which sweep it holds.
Running the same sweep again with the same output resumes it (only the missing runs run, and
the file ends as an uninterrupted sweep's); a file of a different sweep is refused.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Container, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import DqlqrError, ScenarioError
from dqlqr.studies.axes import Axis, SweepError, axes_from, format_value, used_by
from dqlqr.studies.results import ResultRows, SweepTable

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

__all__ = ["Axis", "Batch", "RunResult", "Study", "SweepError", "SweepTable", "sweep"]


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

    def run(self) -> list[RunResult]:
        """:func:`run_batch` of this batch (what a Dask worker calls: :mod:`dqlqr.studies.cluster`
        runs batches without importing this module)."""
        return run_batch(self)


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


def build_study(
    scenario: str | os.PathLike[str] = "paper",
    axes: Sequence[Axis] = (),
    *,
    starts: int = 0,
    spread: float = 0.1,
    seed: int = 0,
) -> Study:
    """Check a sweep and build each grid point's scenario and starts (no run yet).

    Raises
    ------
    SweepError, ScenarioError
        A bad value (named ``key = value``), range, count or spread, before any run.
    """
    from dqlqr.scenario import load_scenario, scenario_data, scenario_from_data

    if not (isinstance(starts, int) and not isinstance(starts, bool) and starts >= 0):
        raise SweepError(f"starts: expected a whole number >= 0, got {starts!r}")
    if starts and not (isinstance(spread, int | float) and math.isfinite(spread) and spread > 0):
        raise SweepError(f"spread: expected an angle > 0 (rad), got {spread!r}")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise SweepError(f"seed: expected a whole number >= 0, got {seed!r}")
    base = load_scenario(scenario)
    data, folder, label = scenario_data(scenario)
    study = Study(label, list(axes), starts, float(spread), seed, base)
    robots: dict[str, Any] = {}
    seen: set[str] = set()
    for combo in itertools.product(*(a.values for a in axes)):
        values = dict(zip((a.key for a in axes), combo, strict=True))
        kind = values.get("controller.kind", base.controller_kind)
        values = {k: (v if used_by(k, kind) else None) for k, v in values.items()}
        ident = json.dumps([format_value(v) for v in values.values()])
        if ident in seen:
            continue
        seen.add(ident)
        point_data = copy.deepcopy(data)
        for key, value in values.items():
            if value is not None:
                table, _, name = key.partition(".")
                point_data.setdefault(table, {})[name] = value
        robot_key = json.dumps(
            {k: v for k, v in point_data.get("robot", {}).items() if k != "q0"},
            sort_keys=True,
            default=str,
        )
        try:
            scn = scenario_from_data(
                point_data,
                folder=folder,
                label=label,
                path=base.path,
                robot=robots.get(robot_key),
            )
        except ScenarioError as exc:
            given = ", ".join(
                f"{k} = {format_value(v)}" for k, v in values.items() if v is not None
            )
            given = given or "the scenario"
            raise SweepError(f"{given}: {exc}") from None
        robots.setdefault(robot_key, scn.robot)
        study.points.append(values)
        study.scenarios.append(scn)
        study.start_q.append(start_configurations(scn, starts, spread, seed))
    return study


def start_configurations(scn: Any, starts: int, spread: float, seed: int) -> Array:
    """``(starts + 1, nq)``: ``q0``, then the random starts of the module docstring."""
    q0 = np.asarray(scn.q0, dtype=np.float64)
    if starts == 0:
        return q0[None, :].copy()
    robot = scn.robot
    if robot.nq != robot.nv:
        raise SweepError(
            f"starts: robot {robot.name!r} has nq = {robot.nq} != nv = {robot.nv} "
            "(continuous joints); random starts need one coordinate per joint"
        )
    lower, upper = robot.lower_limits, robot.upper_limits
    if scn.limits is not None and scn.limits.lower is not None:
        lower = np.maximum(lower, scn.limits.lower)
    if scn.limits is not None and scn.limits.upper is not None:
        upper = np.minimum(upper, scn.limits.upper)
    lo, hi = np.maximum(q0 - spread, lower), np.minimum(q0 + spread, upper)
    u = np.random.default_rng(seed).random((starts, q0.size))
    return np.vstack([q0, lo + u * (hi - lo)])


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


# ----------------------------------------------------------------------- the sweep


def sweep(
    scenario: str | os.PathLike[str] = "paper",
    over: Mapping[str, Any] | Sequence[str] | None = None,
    *,
    starts: int = 0,
    spread: float = 0.1,
    seed: int = 0,
    out: str | os.PathLike[str] | None = None,
    batch_size: int = 64,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
    client: Any = None,
) -> SweepTable:
    """Run a sweep (module docstring) and return its table.

    Parameters
    ----------
    scenario
        A scenario file or built-in name.
    over
        ``{"weights.r": "log:1e-4:1:50", "controller.kind": ["lqr", "k"], ...}`` (a spec
        string as on the command line, or the values), or ``["weights.r=...", ...]``.
    starts, spread, seed
        Random starts per grid point around ``q0``, within ``+-spread`` rad.
    out
        The results CSV; resumed when it holds this sweep's rows (``overwrite`` starts again).
    batch_size
        Runs per batch (one :func:`dqlqr.simulate_many` call); the results do not depend on it.
    progress
        ``progress(done, total)`` in runs, after each batch.
    workers, client
        ``1`` runs in this process; more runs the batches on a local Dask cluster of that
        many processes; a ``distributed.Client`` sends them to its cluster.

    Examples
    --------
    >>> table = dqlqr.sweep("paper", over={"weights.r": "log:1e-3:1e-1:5"})  # doctest: +SKIP
    >>> pandas.DataFrame(table)  # doctest: +SKIP
    """
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise SweepError(f"batch_size: expected a whole number >= 1, got {batch_size!r}")
    if not (isinstance(workers, int) and workers >= 1):
        raise SweepError(f"workers: expected a whole number >= 1, got {workers!r}")
    begin = time.perf_counter()
    study = build_study(scenario, axes_from(over), starts=starts, spread=spread, seed=seed)
    rows = ResultRows(study, out, batch_size)
    rows.open(overwrite)
    batches = study.batches(batch_size, skip=rows.rows)
    if progress is not None:
        progress(len(rows.rows), study.n_runs)

    def done(results: list[RunResult]) -> None:
        rows.add(results)
        rows.write()
        if progress is not None:
            progress(len(rows.rows), study.n_runs)

    if client is None and workers == 1:
        for batch in batches:
            done(run_batch(batch))
    else:
        from dqlqr.studies.cluster import run_on_dask

        run_on_dask(batches, done, workers=workers, client=client)
    rows.write()
    return rows.table(time.perf_counter() - begin)
