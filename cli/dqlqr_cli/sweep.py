"""``dqlqr sweep``: many runs of a scenario over a grid of keys and starts."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from dqlqr_cli.common import emit_json, fail, guarded, refuse_typed
from dqlqr_cli.loading import receding_text, warn_scenario
from dqlqr_cli.outputs import Outputs


class SweepProgress:
    """A progress bar on stderr: runs done, runs per second, time left (silent when quiet
    or when stderr is not a terminal)."""

    def __init__(self, quiet: bool) -> None:
        self.enabled = not quiet and sys.stderr.isatty()
        self._bar: Any = None
        self._task: Any = None
        self._start = time.perf_counter()
        self._first: int | None = None

    def __enter__(self) -> SweepProgress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("sweep"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("runs  {task.fields[rate]} runs/s  left"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                refresh_per_second=2,  # batches take seconds; the client's CPU is the workers'
            )
            self._bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def update(self, done: int, total: int) -> None:
        """``done`` of ``total`` runs (the first call gives the runs a resumed file had)."""
        if self._bar is None:
            return
        if self._first is None:
            self._first = done
            self._task = self._bar.add_task("sweep", total=total, completed=done, rate="-")
            return
        elapsed = time.perf_counter() - self._start
        rate = (done - self._first) / elapsed if elapsed > 0 else 0.0
        self._bar.update(self._task, completed=done, rate=f"{rate:.1f}")


def sweep(
    ctx: typer.Context,
    scenario: Annotated[
        str,
        typer.Argument(metavar="SCENARIO", help="A scenario TOML file or a built-in name."),
    ] = "paper",
    over: Annotated[
        list[str] | None,
        typer.Option(
            "--over",
            help="KEY=VALUES: a scenario key in dotted form (weights.r, controller.kind, "
            "controller.k, time.step, robot.q0, ...) and a comma list (0.1,0.05), a range "
            "log:1e-4:1:50 or lin:1:50:20 (both ends included), or a TOML array [..]. Repeat "
            "for the product grid.",
        ),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="The results CSV, one row per run.")
    ] = ...,  # type: ignore[assignment]
    starts: Annotated[
        int, typer.Option("--starts", help="Random starts per grid point around q0.")
    ] = 0,
    spread: Annotated[
        float, typer.Option("--spread", help="Starts lie within +-RAD of q0 per joint.")
    ] = 0.1,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the random starts.")] = 0,
    batch_size: Annotated[
        int,
        typer.Option(
            "--batch-size",
            help="Runs per batch of the closed loop (the results do not depend on it).",
        ),
    ] = 64,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            help="Parallel worker processes (a local Dask cluster); 1 runs in this process. "
            "Default: the number of cores.",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler", help="Send the batches to this Dask scheduler (tcp://host:8786)."
        ),
    ] = None,
    tls_ca_file: Annotated[
        Path | None, typer.Option("--tls-ca-file", help="TLS: the CA certificate (tls://).")
    ] = None,
    tls_cert: Annotated[
        Path | None, typer.Option("--tls-cert", help="TLS: this client's certificate.")
    ] = None,
    tls_key: Annotated[
        Path | None, typer.Option("--tls-key", help="TLS: this client's private key.")
    ] = None,
    overwrite: Annotated[
        bool,
        typer.Option("--overwrite", help="Start again over an existing results file."),
    ] = False,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Write the error-versus-effort frontier figure (.png)."),
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print one JSON object on stdout.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Hide the progress bar.")] = False,
) -> None:
    """Run a scenario over a grid of keys and start configurations: the error-versus-effort
    trade-off.

    One CSV row per run (run, the swept keys, start, the metrics of `dqlqr simulate --json`,
    status). A failing run is a row with its reason. Running the same sweep again with the
    same -o resumes it: only the missing runs run; a file of another sweep is refused.

    \b
    Examples:
      dqlqr sweep paper --over weights.r=log:1e-4:1:40 --over controller.kind=lqr,k,kff \\
                        --over controller.k=lin:1:40:40 --plot f.png -o r.csv
      dqlqr sweep paper --over weights.r=0.1,0.01,0.001 --starts 20 --spread 0.2 -o s.csv
    """
    with guarded(SWEEP_OPTIONS):
        if starts == 0:
            refuse_typed(
                ctx, ("spread", "seed"), "the random starts'; they go with --starts N (N > 0)"
            )
        from dqlqr.scenario import load_scenario
        from dqlqr.studies.sweep import sweep as run_sweep

        base = load_scenario(scenario)
        warn_scenario(base)
        outputs = Outputs(base.files())
        outputs.add("--out", out, (".csv",))
        outputs.add("--plot", plot)
        cluster = _cluster_args(workers, scheduler, tls_ca_file, tls_cert, tls_key)
        begin = time.perf_counter()
        try:
            with SweepProgress(quiet) as bar, _overwrite_named():
                table = run_sweep(
                    scenario,
                    over or [],
                    starts=starts,
                    spread=spread,
                    seed=seed,
                    out=out,
                    batch_size=batch_size,
                    overwrite=overwrite,
                    progress=bar.update if bar.enabled else None,
                    **cluster,
                )
        finally:
            if cluster.get("client") is not None:
                cluster["client"].close()
        if plot is not None:
            from dqlqr.viz.frontier import plot_frontier

            with outputs.writing() as staged:
                plot_frontier(table, staged("--plot"))
        ok = int(table.ok.sum())
        result: dict[str, Any] = {
            "runs": table.n_runs,
            "ok": ok,
            "failed": table.n_runs - ok,
            "seconds": round(time.perf_counter() - begin, 3),
            "outputs": {option.lstrip("-"): str(path) for option, path in outputs.items()},
            # the scenario's receding horizon (its LQR runs'; a swept window or replan is in
            # each frontier point's keys)
            "receding": base.receding(),
            "frontier": table.frontier(),
        }
        if json_out:
            emit_json(result)
            return
        typer.echo(
            f"swept {scenario}: {result['runs']} runs, {ok} ok, {result['failed']} failed, "
            f"in {result['seconds']:.1f} s -> {out}"
        )
        receding = result["receding"] or {}
        fixed = {k: v for k, v in receding.items() if f"controller.{k}" not in table.swept}
        if fixed:  # a swept window or replan: each point names its own
            typer.echo(f"  lqr runs: {receding_text(fixed)}")
        front = result["frontier"]
        shown = front[:: max(1, -(-len(front) // 12))]
        typer.echo(f"non-dominated: {len(front)} points, {len(shown)} shown (error, velocity):")
        labels = [_point_label(p, table.swept) for p in shown]
        width = max((len(x) for x in labels), default=0)
        for p, label in zip(shown, labels, strict=True):
            typer.echo(f"  {label:{width}s} {p['error']:10.5f} {p['velocity']:10.5f}")
        if plot is not None:
            typer.echo(f"wrote {plot} (--plot)")


def _point_label(point: dict[str, Any], swept: tuple[str, ...]) -> str:
    """A frontier point as the text output names it: its controller, its gain and the values
    of every other swept key (two points never share a label: a grid point is its values)."""
    from dqlqr.studies.axes import format_value

    kind = point["controller"]
    gain_key = "weights.r" if kind == "lqr" else "controller.k"
    label = f"{kind:4s}"
    if point["gain"] is not None:
        label += f" {'r' if kind == 'lqr' else 'k'}={point['gain']:.4g}"
    others = [
        f"{key}={format_value(point[key])}"
        for key in swept
        if key not in ("controller.kind", gain_key) and point.get(key) is not None
    ]
    return label + (f" ({', '.join(others)})" if others else "")


#: The library's parameters as this command's options, for its messages.
SWEEP_OPTIONS = {
    "starts": "--starts",
    "spread": "--spread",
    "seed": "--seed",
    "batch_size": "--batch-size",
    "workers": "--workers",
}


@contextlib.contextmanager
def _overwrite_named() -> Iterator[None]:
    """A results file of another sweep, refused in this command's words (-o, --overwrite)."""
    from dqlqr.errors import DqlqrError

    try:
        yield
    except DqlqrError as exc:
        if exc.key != "overwrite":
            raise
        raise fail(
            f"--out {exc.reason}; remove it, choose another -o, or pass --overwrite to start again"
        ) from None


def _cluster_args(
    workers: int | None,
    scheduler: str | None,
    ca_file: Path | None,
    cert: Path | None,
    key: Path | None,
) -> dict[str, Any]:
    """``workers=`` or ``client=`` for the library: in-process, a local cluster, a scheduler."""
    if workers is not None and workers < 1:
        raise fail(f"--workers {workers}: expected a number of processes >= 1")
    if scheduler is None:
        if any(p is not None for p in (ca_file, cert, key)):
            raise fail("--tls-ca-file, --tls-cert and --tls-key go with --scheduler tls://...")
        return {"workers": workers if workers is not None else cores()}
    if workers is not None:
        raise fail("--workers and --scheduler: give one (the scheduler's workers run the sweep)")
    from dqlqr.studies.cluster import connect

    return {"client": connect(scheduler, ca_file=ca_file, cert=cert, key=key)}


def cores() -> int:
    """The cores this process may run on."""
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
