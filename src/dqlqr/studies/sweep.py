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
inside the joint limits. An arm with continuous joints (``nq > nv``: a (cos, sin) pair each)
draws its ``nv`` joint angles the same way, its continuous joints unbounded.

Every key of the scenario file applies to every run, as ``dqlqr simulate`` of the same
scenario with the same values would read it: each grid point's scenario is read from the
file's tables with the point's values set (a value the file's reader refuses is refused before
any run; a key of an array of tables, ``[[table]]``, is refused), and runs through
:meth:`~dqlqr.scenario.Scenario.simulate_many`, the call ``dqlqr simulate`` makes. Runs whose
tables differ only in the keys of :data:`RUN_KEYS` (the weights, the controller's keys,
``disturbance.modelled``) form a group; each group is cut into batches of ``batch_size``
runs, and a batch is one call of the closed loop (``errors="return"``) after one
:func:`dqlqr.plan_many` for its LQR runs (per solver). A run that cannot be planned, is
refused or diverges is a row whose ``status`` says why; the sweep goes on.

The results file is CSV, one row per run, columns ``run``, the swept keys as given, ``start``,
every number ``dqlqr simulate --json`` reports for the run under its name (the metrics of
:func:`dqlqr.metrics.metrics`, the dynamic plant's among them, ``cost``, and the limit counts
as ``limits.<name>``: :func:`dqlqr.scenario.reported_metrics`), and ``status``. Floats are
written with ``repr`` (they read back to the same bits), and a run gives the same bits
whatever runs share its batch (the batched loop's arithmetic is row by row the same for any
batch), so the file is the same bit for bit whatever the batch size and wherever and in
whatever order the batches ran (one process, a local cluster, a scheduler, interrupted and
resumed). The file is rewritten, atomically, after each completed batch; beside it
``<file>.sweep.json`` records which sweep it holds.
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
#: The keys that may differ between the runs of one batch, and the
#: :class:`~dqlqr.scenario.Scenario` fields they make (replaced per run on the batch's
#: scenario). Runs whose scenarios differ in any other key (every other table of the file,
#: ``robot.q0`` among them: it places a sampled reference and a posture's home) are in
#: different batches, so a key added to the scenario file applies to its runs without being
#: listed here.
RUN_KEYS: dict[str, str] = {
    "weights.s": "weights",
    "weights.q": "weights",
    "weights.r": "weights",
    "weights.rate": "weights",
    "controller.kind": "controller_kind",
    "controller.k": "k",
    "controller.solver": "solver",
    "controller.feedforward": "feedforward",
    "controller.threshold": "threshold",
    "controller.damping": "damping",
    "disturbance.modelled": "disturbance_modelled",
}
RUN_FIELDS = tuple(dict.fromkeys(RUN_KEYS.values()))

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
    """Runs of one group: ``scenario`` is every run's scenario but for :data:`RUN_FIELDS`
    and ``q0``, which each run replaces."""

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
    groups: list[str] = field(default_factory=list)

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
        for run in range(self.n_runs):
            groups.setdefault(self.groups[run // (self.starts + 1)], []).append(run)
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


def group_key(data: Mapping[str, Any]) -> str:
    """What runs of one batch share: a point's scenario tables without :data:`RUN_KEYS`.

    A table all of whose keys are run keys (``[weights]``) reads the same absent and empty, so
    an emptied one is left out; any other table's presence counts (a ``[disturbance]`` table
    drifts the base, an empty ``[limits]`` enforces the URDF's).
    """
    from dqlqr.scenario import SCHEMA

    tables: dict[str, Any] = {}
    for table, keys in data.items():
        if isinstance(keys, Mapping):
            kept = {k: v for k, v in keys.items() if f"{table}.{k}" not in RUN_KEYS}
            per_run = all(f"{table}.{k}" in RUN_KEYS for k in SCHEMA.get(table, ()))
            if kept or not per_run:
                tables[table] = kept
        else:
            tables[table] = keys
    return json.dumps(tables, sort_keys=True, default=str)


def with_values(data: dict[str, Any], values: Mapping[str, Any], label: str) -> dict[str, Any]:
    """A copy of a scenario's tables with ``{"table.key": value}`` set (None: left as is).

    Raises
    ------
    SweepError
        For a key of an array of tables (``[[table]]``): which entry to set is not said.
    """
    out = copy.deepcopy(data)
    for key, value in values.items():
        if value is None:
            continue
        table, _, name = key.partition(".")
        if isinstance(out.get(table), list):
            raise SweepError(
                f"{key}: {label} has an array of tables [[{table}]]; a sweep cannot say "
                f"which entry's {name} to set (sweep a scenario file per value instead)"
            )
        out.setdefault(table, {})[name] = value
    return out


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
        raise SweepError.about("starts", f"expected a whole number >= 0, got {starts!r}")
    if starts and not (isinstance(spread, int | float) and math.isfinite(spread) and spread > 0):
        raise SweepError.about("spread", f"expected an angle > 0 (rad), got {spread!r}")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise SweepError.about("seed", f"expected a whole number >= 0, got {seed!r}")
    base = load_scenario(scenario)
    data, folder, label = scenario_data(scenario, check=False)
    study = Study(label, list(axes), starts, float(spread), seed, base)

    def robot_key(tables: dict[str, Any]) -> str:
        robot = {k: v for k, v in tables.get("robot", {}).items() if k != "q0"}
        return json.dumps(robot, sort_keys=True, default=str)

    robots: dict[str, Any] = {robot_key(data): base.robot}  # loaded once per robot
    seen: set[str] = set()
    for combo in itertools.product(*(a.values for a in axes)):
        values = dict(zip((a.key for a in axes), combo, strict=True))
        kind = values.get("controller.kind", base.controller_kind)
        values = {k: (v if used_by(k, kind) else None) for k, v in values.items()}
        ident = json.dumps([format_value(v) for v in values.values()])
        if ident in seen:
            continue
        seen.add(ident)
        point_data = with_values(data, values, label)
        try:
            scn = scenario_from_data(
                point_data,
                folder=folder,
                label=label,
                path=base.path,
                robot=robots.get(robot_key(point_data)),
            )
        except ScenarioError as exc:
            given = ", ".join(
                f"{k} = {format_value(v)}" for k, v in values.items() if v is not None
            )
            given = given or "the scenario"
            raise SweepError(f"{given}: {exc}") from None
        robots.setdefault(robot_key(point_data), scn.robot)
        study.points.append(values)
        study.scenarios.append(scn)
        study.start_q.append(start_configurations(scn, starts, spread, seed))
        study.groups.append(group_key(point_data))
    return study


def start_configurations(scn: Any, starts: int, spread: float, seed: int) -> Array:
    """``(starts + 1, nq)``: ``q0``, then the random starts of the module docstring."""
    q0 = np.asarray(scn.q0, dtype=np.float64)
    if starts == 0:
        return q0[None, :].copy()
    robot = scn.robot
    if robot.nq != robot.nv:
        return _angle_starts(scn, starts, spread, seed)
    lower, upper = robot.lower_limits, robot.upper_limits
    if scn.limits is not None and scn.limits.lower is not None:
        lower = np.maximum(lower, scn.limits.lower)
    if scn.limits is not None and scn.limits.upper is not None:
        upper = np.minimum(upper, scn.limits.upper)
    lo, hi = np.maximum(q0 - spread, lower), np.minimum(q0 + spread, upper)
    u = np.random.default_rng(seed).random((starts, q0.size))
    return np.vstack([q0, lo + u * (hi - lo)])


def _angle_starts(scn: Any, starts: int, spread: float, seed: int) -> Array:
    """The starts of an arm with continuous joints (``nq > nv``, a (cos, sin) pair each): the
    same draw in joint angles, ``a_j = lo + u_j (hi - lo)`` within ``+-spread`` of ``q0``'s
    angles and, for the joints that have them, the position limits; then as coordinates."""
    robot = scn.robot
    a0 = robot.angles(scn.q0)
    lower, upper = np.full(robot.nv, -np.inf), np.full(robot.nv, np.inf)
    for joint in robot.describe_joints():  # angles of a revolute joint are its coordinate
        if joint["lower"] is not None:
            lower[joint["v_index"]] = joint["lower"]
        if joint["upper"] is not None:
            upper[joint["v_index"]] = joint["upper"]
    lo, hi = np.maximum(a0 - spread, lower), np.minimum(a0 + spread, upper)
    u = np.random.default_rng(seed).random((starts, robot.nv))
    angles = lo + u * (hi - lo)
    return np.vstack([scn.q0, *(robot.configuration(a) for a in angles)])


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
    from dqlqr.planner import plan_many
    from dqlqr.scenario import reported_metrics

    base = batch.scenario
    scns = [dataclasses.replace(base, **r.settings) for r in batch.runs]
    status: dict[int, str] = {}
    controllers: dict[int, Any] = {}
    plans: dict[str, list[int]] = {}
    for i, s in enumerate(scns):
        if s.controller_kind == "lqr" and s.window is None:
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
                controllers[i] = scns[i].lqr_controller(schedule)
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
    def many(idx: list[int]) -> list[Any]:
        # a batch of one rounds differently from batches of two and more (it takes the
        # single-system calls): a lone run runs beside a copy of itself, so that its row has the
        # same bits whatever the batch size
        runs = idx if len(idx) > 1 else idx * 2
        return base.simulate_many(
            np.array([batch.runs[i].q0 for i in runs]),
            [controllers[i] for i in runs],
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
        raise SweepError.about("batch_size", f"expected a whole number >= 1, got {batch_size!r}")
    if not (isinstance(workers, int) and workers >= 1):
        raise SweepError.about("workers", f"expected a whole number >= 1, got {workers!r}")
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
