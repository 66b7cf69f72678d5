"""``dqlqr view``: a saved trace played in meshcat, live or as one HTML file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from dqlqr_cli.common import guarded, refuse_typed
from dqlqr_cli.loading import load_trace, warn_meshes
from dqlqr_cli.options import HostOpt, warn_host
from dqlqr_cli.outputs import Outputs


def view(
    ctx: typer.Context,
    trace_path: Annotated[
        Path, typer.Argument(metavar="TRACE.npz", help="A trace written by simulate --out.")
    ],
    html: Annotated[
        Path | None,
        typer.Option("--html", help="Write one offline HTML file instead of serving it live."),
    ] = None,
    open_browser: Annotated[
        bool, typer.Option("--open", help="Open the live view in the default browser.")
    ] = False,
    port: Annotated[
        int | None, typer.Option("--port", help="The web port of the live meshcat server.")
    ] = None,
    host: HostOpt = "127.0.0.1",
    package_dir: Annotated[
        list[Path] | None,
        typer.Option(
            "--package-dir",
            help="Where the trace's URDF and its meshes are now, if they moved (repeatable).",
        ),
    ] = None,
    measured: Annotated[
        bool,
        typer.Option(
            "--measured",
            help="Play the joints the controller measured (with the plant's noise), not the "
            "arm's: a dynamic run's trace holds both.",
        ),
    ] = False,
    hulls: Annotated[
        bool,
        typer.Option(
            "--hulls",
            help="Also draw the arm's collision model as [collisions] sees it (the URDF's "
            "collision meshes as convex hulls).",
        ),
    ] = False,
) -> None:
    """Play a saved trace in meshcat: live in the browser until Ctrl-C, or as one HTML file.

    \b
    Examples:
      dqlqr view trace.npz --open
      dqlqr view trace.npz --html play.html
      dqlqr view trace.npz --package-dir ~/robots/my_arm_description
    """
    with guarded():
        if html is not None:
            refuse_typed(
                ctx,
                ("open_browser", "port", "host"),
                "the live view's; --html writes the file and serves nothing",
            )
        outputs = Outputs({"the trace": trace_path})
        outputs.add("--html", html)
        trace = load_trace(trace_path)
        from dqlqr.robot import robot_from_spec
        from dqlqr.viz import playback

        spec = trace.meta.get("robot")
        robot = robot_from_spec(spec, package_dirs=package_dir or None) if spec else None
        warn_meshes(robot)
        if html is not None:
            with outputs.writing() as staged:
                playback.write_html(staged("--html"), robot, trace, measured=measured, hulls=hulls)
            typer.echo(f"wrote {html}")
            return
        warn_host(host)
        playback.serve(
            robot,
            trace,
            open_browser=open_browser,
            port=port,
            host=host,
            measured=measured,
            hulls=hulls,
        )
