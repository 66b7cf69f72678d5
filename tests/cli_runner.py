"""The CLI run in this process (Typer's CliRunner) from a folder, for the tests of several files."""

from __future__ import annotations

import os
from pathlib import Path

from typer.testing import CliRunner

from dqlqr_cli.app import app


def run_cli(args: list[str], cwd: Path) -> tuple[int, str, str]:
    """``dqlqr ARGS`` run in ``cwd``: ``(exit code, stdout, stderr)``; a bug raises."""
    old = os.getcwd()
    os.chdir(cwd)
    try:
        result = CliRunner().invoke(app, args)
    finally:
        os.chdir(old)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr
