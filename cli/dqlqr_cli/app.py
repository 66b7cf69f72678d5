"""The ``dqlqr`` command line: thin commands that parse, call the library, and print.

Each command lives in the module named for it (``robots``, ``reproduce``, ``plan``, ``simulate``,
``optimality``, ``view``, ``sweep``, ``run``); this module makes the Typer application and
registers them.
"""

from __future__ import annotations

from typing import Annotated

import typer

from dqlqr_cli.optimality import optimality
from dqlqr_cli.plan import plan
from dqlqr_cli.reproduce import reproduce
from dqlqr_cli.robots import robots
from dqlqr_cli.run import run
from dqlqr_cli.simulate import simulate
from dqlqr_cli.sweep import sweep
from dqlqr_cli.view import view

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


def _version(value: bool) -> None:
    if value:
        from dqlqr import __version__

        typer.echo(f"dqlqr {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Dual quaternion LQR trajectory tracking for robot arms."""


for _command in (robots, reproduce, plan, simulate, optimality, view, sweep, run):
    app.command()(_command)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:  # outside a command's guard (while parsing, importing)
        typer.echo("dqlqr: interrupted", err=True)
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
