"""Output files of one command: checked before any work, written all or nothing.

A command registers each output (``--out trace.npz``, ``--plot fig.png``, ...) first, so a
missing folder is refused before minutes of computing. After the work, every file is written
to a temporary name in its own folder and, only when all of them succeeded, renamed into
place; a failure (or Ctrl-C) on the way removes the temporary files. So a failed command
leaves no output behind, also when several were asked for.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

from dqlqr.errors import InputError, RunError
from dqlqr.files import check_output_path, file_mode, same_file

#: The suffix each output option's format implies.
SUFFIXES: dict[str, tuple[str, ...]] = {
    "--out": (".npz",),
    "--csv": (".csv",),
    "--html": (".html",),
    "--plot": (".png", ".pdf", ".svg"),
}


class Outputs:
    """The output files of a command, by option name (``"--out"``, ``"--csv"``, ...).

    ``inputs`` names the files the command reads (``{"the scenario": path, ...}``): no output
    may be one of them (:func:`dqlqr.files.check_output_path`).
    """

    def __init__(self, inputs: Mapping[str, Path | str | None] | None = None) -> None:
        self._paths: dict[str, Path] = {}
        self._inputs = dict(inputs or {})

    def add(self, option: str, path: Path | None, suffixes: tuple[str, ...] = ()) -> None:
        """Register ``path`` for ``option`` (None: not asked for), checking it can be written.

        ``suffixes`` defaults to the one of the option (:data:`SUFFIXES`).

        Raises
        ------
        InputError
            If the folder does not exist, is a file or is not writable, the path is a folder,
            an input of the command, another option's file, or its suffix is not one of
            ``suffixes``.
        """
        if path is None:
            return
        where = f"{option} {path}"
        wanted = suffixes or SUFFIXES.get(option, ())
        check_output_path(
            path,
            f"out{wanted[0]}" if wanted else "out.npz",
            label=where,
            suffixes=wanted,
            inputs=self._inputs,
        )
        for other, p in self._paths.items():
            if same_file(p, path):
                raise InputError(f"{where}: {other} writes the same file")
        self._paths[option] = path

    def __contains__(self, option: str) -> bool:
        return option in self._paths

    def __bool__(self) -> bool:
        return bool(self._paths)

    def path(self, option: str) -> Path:
        """The final path registered for ``option``."""
        return self._paths[option]

    def items(self) -> list[tuple[str, Path]]:
        """``(option, path)`` pairs in registration order."""
        return list(self._paths.items())

    @contextlib.contextmanager
    def writing(self) -> Iterator[Callable[[str], Path]]:
        """Yield ``staged(option)``: a temporary path beside the final one, same suffix.

        Write each output to its staged path inside the block. When the block ends normally,
        every staged file is renamed to its final path; when it raises (or is interrupted),
        the staged files are removed and nothing is renamed.
        """
        staged: dict[str, Path] = {}

        def stage(option: str) -> Path:
            final = self._paths[option]
            fd, tmp = tempfile.mkstemp(
                prefix=f".{final.name}.", suffix=f".partial{final.suffix}", dir=final.parent
            )
            os.close(fd)
            staged[option] = Path(tmp)
            return staged[option]

        try:
            try:
                yield stage
                mode = file_mode()
                for option, tmp in list(staged.items()):
                    os.chmod(tmp, mode)  # temporary files are private (0600); outputs are not
                    os.replace(tmp, self._paths[option])
                    del staged[option]
            except OSError as exc:
                # the file being written when it failed: the last one staged
                last = next(reversed(staged), None)
                where = f"{last} {self._paths[last]}" if last else "writing the outputs"
                reason = exc.strerror or str(exc)
                code = (
                    f" (errno {exc.errno}, {errno.errorcode.get(exc.errno, '?')})"
                    if exc.errno
                    else ""
                )
                raise RunError(f"{where}: cannot write the file: {reason}{code}") from None
        finally:
            for tmp in staged.values():
                with contextlib.suppress(OSError):
                    tmp.unlink()
