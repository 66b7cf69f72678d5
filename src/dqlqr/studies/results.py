"""A sweep's results: the rows as CSV cells and their file, the table by column, the frontier.

The file is CSV, one row per run: ``run``, the swept keys as given, ``start``, every metric
of the runs (:func:`dqlqr.metrics.metrics`, as ``dqlqr simulate --json`` reports them) and
``status``. Floats are written with ``repr``, so they read back to the same bits. Beside it,
``<file>.sweep.json`` records which sweep it holds.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.studies.axes import SweepError, format_value, plain, toml_value

Array = NDArray[np.float64]


class SweepTable(dict[str, np.ndarray]):
    """A sweep's results as columns: ``{name: numpy array}``, one entry per run.

    A plain ``dict`` subclass, so ``pandas.DataFrame(table)`` is a DataFrame and
    ``table["error"]`` a float array. Columns: ``run``, ``start`` (int), each swept key (float
    where every value is a number, NaN where empty; else objects, None where empty), each
    metric (float, NaN for a failed run) and ``status`` (str).

    Attributes
    ----------
    swept
        The swept keys, in the order given.
    metric_names
        The metric columns.
    meta
        ``scenario`` (its name), ``controller`` (the scenario's own kind), ``r`` and ``k``
        (its own gains), ``starts``, ``seconds``.
    """

    def __init__(
        self,
        columns: Mapping[str, np.ndarray],
        swept: Sequence[str],
        metric_names: Sequence[str],
        meta: Mapping[str, Any],
    ) -> None:
        super().__init__(columns)
        self.swept = tuple(swept)
        self.metric_names = tuple(metric_names)
        self.meta = dict(meta)

    @property
    def n_runs(self) -> int:
        """The number of rows."""
        return int(self["run"].size)

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Which runs completed."""
        return np.asarray(self["status"] == "ok", dtype=bool)

    def controller_kinds(self) -> NDArray[Any]:
        """Each run's controller kind (the swept ``controller.kind``, else the scenario's)."""
        if "controller.kind" in self:  # kinds read in any case, as the scenario reads them
            kinds = [k.casefold() if isinstance(k, str) else k for k in self["controller.kind"]]
            return np.array(kinds, dtype=object)
        return np.full(self.n_runs, self.meta.get("controller", "lqr"), dtype=object)

    def gains(self) -> Array:
        """Each run's gain: ``r`` for LQR (NaN if not a number), ``k`` for K and K+FF."""
        kinds = self.controller_kinds()
        out = np.full(self.n_runs, np.nan)
        for kind, key, default in (
            ("lqr", "weights.r", self.meta.get("r")),
            ("k", "controller.k", self.meta.get("k")),
            ("kff", "controller.k", self.meta.get("k")),
        ):
            sel = kinds == kind
            if key in self and self[key].dtype.kind == "f":
                out[sel] = self[key][sel]
            elif isinstance(default, int | float):
                out[sel] = float(default)
        return out

    def frontier(self) -> list[dict[str, Any]]:
        """The grid points no other beats on both error and velocity (medians over starts),
        by increasing velocity: ``{"controller", "gain", <swept keys>, "error", "velocity",
        "runs"}``."""
        return [p.as_dict(self.swept) for p in frontier_points(self) if p.nondominated]


@dataclass
class FrontierPoint:
    """A grid point on the error-versus-effort plane (medians and 10-90 % over starts)."""

    kind: str
    gain: float
    values: dict[str, Any]
    runs: list[int]
    error: float
    velocity: float
    error_band: tuple[float, float]
    velocity_band: tuple[float, float]
    nondominated: bool = False
    #: The median ``peak_command_rate`` (1/s) over its starts (NaN without the column), and
    #: whether no point beats it on (Err., Vel., peak command rate) together.
    command_rate: float = math.nan
    nondominated_3d: bool = False
    #: The median ``command_variation`` over its starts (NaN without the column).
    command_variation: float = math.nan

    def family(self, swept: Sequence[str]) -> tuple[str, tuple[tuple[str, str], ...]]:
        """The curve it belongs to: its controller kind and the other swept keys' values."""
        gain_key = "weights.r" if self.kind == "lqr" else "controller.k"
        others = tuple(
            (k, format_value(self.values[k]))
            for k in swept
            if k not in ("controller.kind", gain_key) and self.values.get(k) is not None
        )
        return self.kind, others

    def as_dict(self, swept: Sequence[str]) -> dict[str, Any]:
        """JSON-able: controller, gain, swept values, error, velocity, runs."""
        return {
            "controller": self.kind,
            "gain": None if math.isnan(self.gain) else self.gain,
            **{k: self.values.get(k) for k in swept},
            "error": self.error,
            "velocity": self.velocity,
            "runs": self.runs,
        }


def frontier_points(table: SweepTable) -> list[FrontierPoint]:
    """The table's grid points with completed runs, by increasing velocity; the
    non-dominated ones (none has both less error and less velocity, one strictly) marked."""
    kinds, gains, ok = table.controller_kinds(), table.gains(), table.ok
    points: dict[tuple[Any, ...], list[int]] = {}
    for i in range(table.n_runs):
        if ok[i]:
            key = tuple(format_value(_cell(table[k][i])) for k in table.swept)
            points.setdefault(key, []).append(i)
    out = []
    for rows in points.values():
        err, vel = table["error"][rows], table["velocity"][rows]
        rate = table["peak_command_rate"][rows] if "peak_command_rate" in table else None
        var = table["command_variation"][rows] if "command_variation" in table else None
        i0 = rows[0]
        out.append(
            FrontierPoint(
                kind=str(kinds[i0]),
                gain=float(gains[i0]),
                values={k: _cell(table[k][i0]) for k in table.swept},
                runs=[int(table["run"][i]) for i in rows],
                error=float(np.median(err)),
                velocity=float(np.median(vel)),
                error_band=(float(np.percentile(err, 10)), float(np.percentile(err, 90))),
                velocity_band=(float(np.percentile(vel, 10)), float(np.percentile(vel, 90))),
                command_rate=math.nan if rate is None else float(np.median(rate)),
                command_variation=math.nan if var is None else float(np.median(var)),
            )
        )
    out.sort(key=lambda p: (p.velocity, p.error))
    best = math.inf
    for p in out:  # by velocity: non-dominated iff its error beats every cheaper point's
        if p.error < best:
            p.nondominated = True
            best = p.error
    for p in out:  # the three objectives: none at most as bad on all three, better on one
        a = (p.error, p.velocity, p.command_rate)
        p.nondominated_3d = not any(
            all(y <= x for x, y in zip(a, b, strict=True)) and b != a
            for b in ((q.error, q.velocity, q.command_rate) for q in out)
        )
    return out


def _cell(v: Any) -> Any:
    if isinstance(v, float | np.floating) and math.isnan(v):
        return None
    return plain(v)


class ResultRows:
    """A sweep's completed rows as CSV cells, and the file that keeps them.

    ``study`` is the sweep's :class:`~dqlqr.studies.sweep.Study`, and :meth:`add` takes its
    :class:`~dqlqr.studies.sweep.RunResult` rows (typed ``Any`` here: this module is imported by
    :mod:`~dqlqr.studies.sweep`, not the other way round).
    """

    def __init__(
        self, study: Any, path: str | os.PathLike[str] | None = None, batch_size: int = 64
    ) -> None:
        self.study = study
        self.batch_size = batch_size
        self.path = None if path is None else Path(path)
        self.rows: dict[int, tuple[dict[str, str], str]] = {}
        self._ident: dict[str, Any] | None = None
        self._text: dict[int, str] = {}  # each row's CSV line, for the metric columns below
        self._text_names: list[str] = []

    @property
    def sidecar(self) -> Path:
        """``<file>.sweep.json``: which sweep the file holds."""
        assert self.path is not None
        return self.path.with_name(self.path.name + ".sweep.json")

    def open(self, overwrite: bool = False) -> None:
        """Check the output; resume from it when it holds rows of this same sweep.

        Raises
        ------
        SweepError
            If the file holds another sweep's results (or its rows do not match this sweep).
        """
        from dqlqr.files import check_output_path

        if self.path is None:
            return
        check_output_path(
            self.path, "results.csv", suffixes=(".csv",), inputs=self.study.base.files()
        )
        ident = {
            "sweep": self.study.digest(),
            "batch_size": self.batch_size,
            **self.study.identity(),
        }
        if self.path.exists() and not overwrite:
            try:
                recorded = json.loads(self.sidecar.read_text())
                digest = recorded["sweep"]
            except (OSError, ValueError, KeyError, TypeError):
                digest = None
            if digest != ident["sweep"]:
                why = "of a different sweep" if digest else f"without {self.sidecar.name}"
                found = f"{self.path}: exists, a results file {why}"
                raise SweepError(
                    f"{found}; remove it, choose another output, or start again over it "
                    "(overwrite=True)",
                    key="overwrite",
                    value=str(self.path),
                    reason=found,
                )
            self._read()
        elif self.path.exists():
            self.path.unlink()
        self._ident = ident

    def _read(self) -> None:
        assert self.path is not None
        study = self.study
        try:
            with self.path.open(newline="", encoding="utf-8") as f:
                lines = list(csv.reader(f))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise SweepError(f"{self.path}: cannot read the results file ({exc})") from None
        head = ["run", *(a.key for a in study.axes), "start"]
        if not lines or lines[0][: len(head)] != head or lines[0][-1] != "status":
            raise SweepError(f"{self.path}: not this sweep's results (header {lines[:1]})")
        names = lines[0][len(head) : -1]
        for n, cells in enumerate(lines[1:], start=2):
            try:
                run = int(cells[0])
                ok = len(cells) == len(lines[0]) and 0 <= run < study.n_runs
                ok = ok and cells[1 : len(head)] == study.key_cells(run) and run not in self.rows
            except (ValueError, IndexError):
                ok = False
            if not ok:
                raise SweepError(f"{self.path}: line {n} is not a row of this sweep")
            metrics = {k: v for k, v in zip(names, cells[len(head) : -1], strict=True) if v}
            self.rows[run] = (metrics, cells[-1])

    def add(self, results: Iterable[Any]) -> None:
        """Record completed runs (metrics as ``repr`` of their floats)."""
        for r in results:
            self.rows[r.run] = ({k: repr(float(v)) for k, v in r.metrics.items()}, r.status)
            self._text.pop(r.run, None)

    def metric_names(self) -> list[str]:
        """The metric columns: every metric of the rows, in order of first appearance."""
        names: dict[str, None] = {}
        for run in sorted(self.rows):
            names.update(dict.fromkeys(self.rows[run][0]))
        return list(names)

    def header(self) -> list[str]:
        """``run``, the swept keys, ``start``, the metrics, ``status``."""
        return ["run", *(a.key for a in self.study.axes), "start", *self.metric_names(), "status"]

    def lines(self) -> list[list[str]]:
        """Every completed row's cells, by run."""
        names = self.metric_names()
        return [self._cells(run, names) for run in sorted(self.rows)]

    def _cells(self, run: int, names: Sequence[str]) -> list[str]:
        metrics, status = self.rows[run]
        return [str(run), *self.study.key_cells(run), *(metrics.get(k, "") for k in names), status]

    def write(self) -> None:
        """Rewrite the file with every completed row, atomically.

        Each row is encoded once (again only should the metric columns change), so a rewrite
        after each batch costs the client a join and a write, not the whole table's cells.
        """
        from dqlqr.files import atomic_write_bytes

        if self.path is None:
            return
        if self._ident is not None:  # first: the file is never without its sweep's record
            atomic_write_bytes(self.sidecar, (json.dumps(self._ident, indent=2) + "\n").encode())
            self._ident = None
        names = self.metric_names()
        if names != self._text_names:
            self._text, self._text_names = {}, names
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")

        def line(cells: list[str]) -> str:
            buf.seek(0)
            buf.truncate()
            writer.writerow(cells)
            return buf.getvalue()

        for run in self.rows.keys() - self._text.keys():
            self._text[run] = line(self._cells(run, names))
        head = line(["run", *(a.key for a in self.study.axes), "start", *names, "status"])
        text = head + "".join(self._text[run] for run in sorted(self.rows))
        atomic_write_bytes(self.path, text.encode("utf-8"))

    def table(self, seconds: float = math.nan) -> SweepTable:
        """The rows as a :class:`SweepTable`."""
        study = self.study
        header, lines = self.header(), self.lines()
        cols = list(zip(*lines, strict=True)) if lines else [()] * len(header)
        columns: dict[str, np.ndarray] = {}
        keys = [a.key for a in study.axes]
        names = self.metric_names()
        for name, cells in zip(header, cols, strict=True):
            if name in ("run", "start"):
                columns[name] = np.array([int(c) for c in cells], dtype=np.int64)
            elif name in names:
                columns[name] = np.array([float(c) if c else np.nan for c in cells])
            elif name == "status":
                columns[name] = np.array(cells, dtype=object)
            else:
                columns[name] = _key_column(cells)
        base = study.base
        meta = {
            "scenario": study.name,
            "controller": base.controller_kind,
            "r": base.weights.r.describe(),
            "k": base.k,
            "window": base.window,
            "replan": base.replan,
            "starts": study.starts,
            "seconds": seconds,
        }
        return SweepTable(columns, keys, names, meta)


def _key_column(cells: Sequence[str]) -> np.ndarray:
    values = [toml_value(c) if c else None for c in cells]
    numbers = [v for v in values if v is not None]
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in numbers):
        return np.array([np.nan if v is None else float(v) for v in values])
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):  # one by one: lists stay lists, not a 2-D array
        out[i] = v
    return out
