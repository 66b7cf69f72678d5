"""Writing output files safely: checked destinations, and never a half-written file.

Every file dqlqr writes (schedules, traces, figures, HTML pages) goes through
:func:`atomic_write`: the content goes to a temporary file in the destination's folder, is
flushed to disk, and then replaces the destination in one rename, so a reader (or a crash, or
Ctrl-C) never leaves a partial file behind.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

from dqlqr.errors import InputError


def check_output_path(path: str | os.PathLike[str], example: str = "out.npz") -> Path:
    """``path`` as a :class:`Path` whose folder exists and which is not itself a folder."""
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise InputError(f"{path}: the output folder {folder} does not exist")
    if path.is_dir():
        raise InputError(f"{path}: is a folder; expected a file name such as {example}")
    return path


def file_mode() -> int:
    """``0o666`` less the umask: the mode ``open()`` gives a new file (``mkstemp`` gives 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write(f)`` on a temporary binary file beside ``path``, then rename it to ``path``.

    Raises
    ------
    InputError
        If the folder does not exist or ``path`` is a folder (nothing is written then).
    """
    path = check_output_path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """:func:`atomic_write` of a ready ``bytes`` object."""

    def write(f: IO[bytes]) -> None:
        f.write(data)

    return atomic_write(path, write)
