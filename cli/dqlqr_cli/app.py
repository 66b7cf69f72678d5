"""The ``dqlqr`` command line: thin commands that parse, call the library, and print."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from dqlqr_cli.common import Progress, emit_json, fail, guarded

app = typer.Typer(
    name="dqlqr",
    help=(
        "Dual quaternion LQR trajectory tracking for robot arms: plan the optimal schedule, "
        "simulate the closed loop, compare with the classic controllers, and watch it in the "
        "browser."
    ),
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
)

QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Hide the progress bar.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]


@app.command()
def robots(json_out: JsonOpt = False) -> None:
    """List the built-in robots: name, DOF, tool frame, source.

    Example: dqlqr robots --json
    """
    with guarded():
        from dqlqr.robot import BUILTINS, load_robot

        rows = []
        for spec in BUILTINS.values():
            robot = load_robot(spec.name)
            rows.append(
                {
                    "name": spec.name,
                    "dof": robot.nv,
                    "nq": robot.nq,
                    "frame": spec.frame,
                    "source": spec.source,
                    "description": spec.description,
                }
            )
        if json_out:
            emit_json({"robots": rows})
            return
        typer.echo(f"{'name':16s} {'DOF':>3s}  {'tool frame':16s} {'source':20s} description")
        for r in rows:
            typer.echo(
                f"{r['name']:16s} {r['dof']:3d}  {r['frame']:16s} {r['source']:20s} "
                f"{r['description']}"
            )


@app.command()
def reproduce(
    json_out: JsonOpt = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Folder for fig1.png and fig2.png.")
    ] = None,
    html: Annotated[
        Path | None, typer.Option("--html", help="Folder for one offline HTML per controller.")
    ] = None,
    solver: Annotated[
        str, typer.Option(help="Riccati integration: euler (the paper's), rk4 or lsoda.")
    ] = "euler",
    quiet: QuietOpt = False,
) -> None:
    """Regenerate the paper's Section IV: Table I beside the paper's values.

    Runs the COMAU Smart Six from theta0 on the paper's reference for 3 s at 1 ms with
    DQ-LQR (r = 0.1, 0.05, 0.001) and the K and K+FF controllers (k = 10).

    Example: dqlqr reproduce --plot figs --html figs
    """
    with guarded():
        for folder, flag in ((plot, "--plot"), (html, "--html")):
            if folder is not None and not folder.is_dir():
                raise fail(f"{flag} {folder}: the output folder does not exist")
        from dqlqr import paper

        with Progress(quiet) as bar:
            traces = paper.run(solver=solver, progress=bar.update if bar.enabled else None)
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
        if json_out:
            emit_json({"rows": table, "acceleration_note": paper.ACCELERATION_NOTE})
            return
        typer.echo("Table I: integral norms over [0, 3] s (ours, the paper's, difference)")
        typer.echo(paper.format_table(table))
        typer.echo("")
        typer.echo(paper.ACCELERATION_NOTE)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
