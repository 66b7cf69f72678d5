"""Shared pieces of the commands: error handling, JSON output, progress on stderr."""

from __future__ import annotations

import contextlib
import errno
import json
import math
import sys
from collections.abc import Callable, Iterator
from typing import Any

import typer


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``dqlqr: error: message`` on stderr and return the Exit to raise.

    The message stays one line: control characters (a newline in a scenario key, say) are
    written escaped, ``\\n``.
    """
    typer.echo(f"dqlqr: error: {_one_line(message)}", err=True)
    return typer.Exit(code=code)


def refuse_typed(ctx: typer.Context, names: tuple[str, ...], reason: str) -> None:
    """Refuse the options ``names`` (parameter names) typed on the command line, which the
    command would not read this time: ``--open, --port: <reason>`` (exit 2). An option left at
    its default passes."""
    typed = [
        param.opts[0]
        for param in ctx.command.params
        if param.name in names and _source(ctx, param.name) == "COMMANDLINE"
    ]
    if typed:
        raise fail(f"{', '.join(typed)}: {reason}")


def _source(ctx: typer.Context, name: str) -> str | None:
    # by its name: typer bundles its own click, whose ParameterSource is not click's
    source = ctx.get_parameter_source(name)
    return None if source is None else source.name


def warn(message: str) -> None:
    """Print ``dqlqr: warning: message`` on stderr (one line); the command goes on."""
    typer.echo(f"dqlqr: warning: {_one_line(message)}", err=True)


def _one_line(text: str) -> str:
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


@contextlib.contextmanager
def guarded(options: dict[str, str] | None = None) -> Iterator[None]:
    """Turn dqlqr errors into one line on stderr and exit 2 (bad input) or 1 (failed run).

    ``options`` maps the library's parameter names to the command's options
    (``{"batch_size": "--batch-size"}``): an error about such a parameter (its ``key``) names
    the option the user typed instead. Errors of the machine, not of dqlqr (a full disk, an
    allocation that fails), are one line and exit 1 too, never a traceback.
    """
    from dqlqr.errors import DqlqrError
    from dqlqr_cli import command_started

    command_started()
    try:
        yield
    except DqlqrError as exc:
        option = (options or {}).get(exc.key or "")
        message = str(exc)
        if option is not None and message.startswith(f"{exc.key}: "):
            message = f"{option}: {exc.reason}"
        raise fail(message, exc.exit_code) from None
    except KeyboardInterrupt:
        typer.echo("dqlqr: interrupted", err=True)
        raise typer.Exit(code=130) from None
    except MemoryError:
        raise fail(
            "out of memory: the run needs more memory than is available; use a shorter "
            "horizon or a coarser step",
            1,
        ) from None
    except BrokenPipeError:
        raise _stdout_closed() from None
    except OSError as exc:  # a full disk, a vanished folder, an I/O error: not a dqlqr bug
        raise fail(os_error_text(exc), 1) from None


#: The exit status of a command whose output pipe closed: killed by SIGPIPE (128 + 13), as
#: `yes | head -1` and other command-line tools end.
SIGPIPE_EXIT = 141


def _stdout_closed() -> typer.Exit:
    """End quietly when the reader of stdout has gone (``dqlqr reproduce | head -1``): what is
    still buffered goes to /dev/null, so that flushing at exit does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout not a real file (a test runner's buffer)
        pass
    return typer.Exit(code=SIGPIPE_EXIT)


def os_error_text(exc: OSError) -> str:
    """``"<file>: <reason> (errno N)"`` for an operating-system error, on one line."""
    name = exc.filename if exc.filename is not None else "dqlqr"
    reason = exc.strerror or str(exc) or type(exc).__name__
    code = f" (errno {exc.errno}, {errno.errorcode.get(exc.errno, '?')})" if exc.errno else ""
    return f"{name}: {reason}{code}"


def emit_json(obj: Any) -> None:
    """Print one JSON object on stdout (NaN and infinity are refused: they are not JSON)."""
    typer.echo(json.dumps(_finite(obj), indent=2, allow_nan=False))


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


class Progress:
    """A rich progress bar on stderr, silent with ``quiet`` or when stderr is not a terminal."""

    def __init__(self, quiet: bool) -> None:
        self.enabled = not quiet and sys.stderr.isatty()
        self._progress: Any = None
        self._tasks: dict[str, Any] = {}

    def __enter__(self) -> Progress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                TextColumn("{task.description:>14s}"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=False,
            )
            self._progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def update(self, label: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` for the task ``label``."""
        if self._progress is None:
            return
        if label not in self._tasks:
            self._tasks[label] = self._progress.add_task(label, total=total)
        self._progress.update(self._tasks[label], completed=done, total=total)

    def bind(self, label: str) -> Callable[[int, int], None] | None:
        """A ``progress(k, N)`` callback for the library, or None when silent."""
        if self._progress is None:
            return None
        return lambda k, n: self.update(label, k, n)
