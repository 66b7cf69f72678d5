"""sphinx-click on Typer's command.

Typer (0.29) ships its own copy of click as ``typer._click`` and its own parameter classes
(``TyperOption``, ``TyperArgument``, ``TyperGroup``), so sphinx-click's ``isinstance`` tests
against the ``click`` package never match Typer's command. This extension points sphinx-click's
``click`` name at Typer's classes; everything else sphinx-click does is unchanged.

``dqlqr_command`` is the command to document: ``typer.main.get_command(app)`` of
:mod:`dqlqr_cli.app` (``.. click:: typer_click:dqlqr_command``). Two facts of click that Typer's
classes lack are filled in for sphinx-click (see :func:`setup`).
"""

from __future__ import annotations

import types
from typing import Any

import sphinx_click.ext
import typer.core
import typer.main
from typer._click import core as _core
from typer._click import formatting as _formatting

from dqlqr_cli.app import app

dqlqr_command = typer.main.get_command(app)

_CLICK = types.SimpleNamespace(
    Context=_core.Context,
    Command=_core.Command,
    Group=typer.core.TyperGroup,
    MultiCommand=typer.core.TyperGroup,
    Option=typer.core.TyperOption,
    Argument=typer.core.TyperArgument,
    core=types.SimpleNamespace(Option=typer.core.TyperOption),
    formatting=_formatting,
    # Typer has neither (its choices are Enums, its groups no collections): never matched
    Choice=type("NoChoice", (), {}),
    CommandCollection=type("NoCommandCollection", (), {}),
)


def setup(app: Any) -> dict[str, Any]:
    sphinx_click.ext.click = _CLICK  # type: ignore[attr-defined]
    # click's Option.type, which Typer's parameters do not have: sphinx-click only asks whether
    # it is a click.Choice (to list the choices; Typer's help text says them already)
    for cls in (typer.core.TyperOption, typer.core.TyperArgument):
        if not hasattr(cls, "type"):
            cls.type = None  # type: ignore[attr-defined]
    # click's Argument.human_readable_name, as click defines it: the metavar, else NAME
    if not hasattr(typer.core.TyperArgument, "human_readable_name"):
        typer.core.TyperArgument.human_readable_name = property(  # type: ignore[attr-defined]
            lambda self: self.metavar or str(self.name).upper()
        )
    return {"parallel_read_safe": True, "parallel_write_safe": True}
