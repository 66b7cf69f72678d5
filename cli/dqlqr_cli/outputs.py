"""Output files of one command: checked before any work, written all or nothing.

A command registers each output (``--out trace.npz``, ``--plot fig.png``, ...) first, so a
missing folder is refused before minutes of computing. After the work, every file is written
to a temporary name in its own folder and, only when all of them succeeded, renamed into
place; a failure (or Ctrl-C) on the way removes the temporary files. So a failed command
leaves no output behind, also when several were asked for.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from dqlqr.errors import InputError
from dqlqr.files import file_mode


class Outputs:
    """The output files of a command, by option name (``"--out"``, ``"--csv"``, ...)."""

    def __init__(self) -> None:
        self._paths: dict[str, Path] = {}

    def add(self, option: str, path: Path | None, suffixes: tuple[str, ...] = ()) -> None:
        """Register ``path`` for ``option`` (None: not asked for), checking it can be written.

        Raises
        ------
        InputError
            If the folder does not exist or is not writable, the path is a folder, another
            option names the same file, or the suffix is not one of ``suffixes``.
        """
        if path is None:
            return
        where = f"{option} {path}"
        folder = path.parent
        if not folder.is_dir():
            raise InputError(f"{where}: the output folder {folder} does not exist")
        if path.is_dir():
            raise InputError(f"{where}: is a folder, expected a file name")
        if not os.access(folder, os.W_OK):
            raise InputError(f"{where}: the output folder {folder} is not writable")
        if suffixes and path.suffix.lower() not in suffixes:
            raise InputError(
                f"{where}: expected a file name ending in {' or '.join(suffixes)}, "
                f"got {path.suffix or 'no suffix'}"
            )
        for other, p in self._paths.items():
            if p.resolve() == path.resolve():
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
            yield stage
            mode = file_mode()
            for option, tmp in list(staged.items()):
                os.chmod(tmp, mode)  # temporary files are private (0600); outputs are not
                os.replace(tmp, self._paths[option])
                del staged[option]
        finally:
            for tmp in staged.values():
                with contextlib.suppress(OSError):
                    tmp.unlink()
