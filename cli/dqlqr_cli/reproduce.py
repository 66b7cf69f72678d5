"""``dqlqr reproduce``: the paper's Section IV and Table I."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Annotated

import typer

from dqlqr_cli.common import Progress, emit_json, fail, guarded
from dqlqr_cli.options import JsonOpt, QuietOpt, any_case


def reproduce(
    json_out: JsonOpt = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Folder for fig1.png and fig2.png.")
    ] = None,
    html: Annotated[
        Path | None, typer.Option("--html", help="Folder for one offline HTML per controller.")
    ] = None,
    step: Annotated[
        float,
        typer.Option(
            "--step",
            help="The grid step (s): 0.01, the reading that reproduces all of Table I; 0.001, "
            "the first reading (with --feedforward current).",
        ),
    ] = 0.01,
    feedforward: Annotated[
        str,
        typer.Option(
            "--feedforward",
            callback=any_case("dqlqr.scenario.spec:FEEDFORWARDS"),
            help="K+FF's feed-forward vec(x* dh_d): desired (x = h_d) or current (x = h, the "
            "literal formula).",
        ),
    ] = "desired",
    solver: Annotated[
        str | None,
        typer.Option(
            callback=any_case("dqlqr.planner:SOLVERS"),
            help="Riccati integration: euler, rk4 or lsoda; default rk4 above 1 ms, euler "
            "(the paper's finite difference) at 1 ms and finer.",
        ),
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Regenerate the paper's Section IV: Table I beside the paper's values.

    Runs the COMAU Smart Six from theta0 on the paper's reference for 3 s at 10 ms with
    DQ-LQR (r = 0.1, 0.05, 0.001) and the K and K+FF controllers (k = 10). Err., Vel. and
    Acc. are the metrics error, velocity and speed_variation.

    Example: dqlqr reproduce --plot figs --html figs; the first reading: dqlqr reproduce
    --step 0.001 --feedforward current
    """
    with guarded({"step": "--step", "feedforward": "--feedforward", "solver": "--solver"}):
        for folder, flag in ((plot, "--plot"), (html, "--html")):
            if folder is not None and not folder.is_dir():
                raise fail(f"{flag} {folder}: the output folder does not exist")
        from dqlqr import paper

        with Progress(quiet) as bar:
            traces = paper.run(
                step=step,
                feedforward=feedforward,
                solver=solver,
                progress=bar.update if bar.enabled else None,
            )
        table = paper.rows(traces)
        if plot is not None:
            from dqlqr.viz import figures

            by_slug = {case.slug: tr for case, tr in traces.items()}
            figures.figure1(
                {c.label: traces[c] for c in paper.CASES if c.controller == "lqr"},
                plot / "fig1.png",
            )
            figures.figure2(
                by_slug["lqr_r0.001"], by_slug["k_k10"], by_slug["kff_k10"], plot / "fig2.png"
            )
        if html is not None:
            from dqlqr.viz import playback

            for case, trace in traces.items():
                playback.write_html(html / f"{case.slug}.html", None, trace)
        used = paper.default_solver(step) if solver is None else solver
        if json_out:
            emit_json(
                {
                    "rows": table,
                    "step": step,
                    "feedforward": feedforward,
                    "solver": used,
                    "row_metrics": {
                        key: {"metric": name, "definition": paper.ROW_DEFINITIONS[key]}
                        for key, name in paper.ROW_METRICS.items()
                    },
                    "acceleration_note": paper.ACCELERATION_NOTE,
                }
            )
            return
        typer.echo("Table I: integral norms over [0, 3] s (ours, the paper's, difference)")
        typer.echo(f"step {step:g} s, K+FF feed-forward {feedforward}, Riccati solver {used}")
        typer.echo(paper.format_table(table))
        typer.echo("")
        typer.echo(textwrap.fill(paper.ACCELERATION_NOTE, width=96))
