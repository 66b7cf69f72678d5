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
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from dqlqr.errors import DqlqrError, InputError


def check_output_path(
    path: str | os.PathLike[str],
    example: str = "out.npz",
    *,
    label: str | None = None,
    suffixes: Sequence[str] = (),
    inputs: Mapping[str, str | os.PathLike[str] | None] | None = None,
) -> Path:
    """``path`` as a :class:`Path` that an output may be written to, or an :class:`InputError`.

    Refused: a folder that does not exist, is a file or is not writable; ``path`` itself a
    folder; a suffix not in ``suffixes`` (when given, compared case-insensitively); and ``path``
    naming one of ``inputs`` (``{"the scenario": "ur5.toml", ...}``, the files the command
    reads), compared by real path (symlinks and relative spellings resolved, hard links by
    inode), so an output never replaces an input. Messages start with ``label`` (default: the
    path).
    """
    path = Path(path)
    where = label or str(path)
    folder = path.parent
    if not folder.is_dir():
        if folder.exists():
            raise InputError(f"{where}: the output folder {folder} is a file, not a folder")
        raise InputError(f"{where}: the output folder {folder} does not exist")
    if path.is_dir():
        raise InputError(f"{where}: is a folder, expected a file name such as {example}")
    if not os.access(folder, os.W_OK):
        raise InputError(f"{where}: the output folder {folder} is not writable")
    wanted = tuple(s.lower() for s in suffixes)
    if wanted and path.suffix.lower() not in wanted:
        raise InputError(
            f"{where}: expected a file name ending in {' or '.join(suffixes)}, "
            f"got {path.suffix or 'no suffix'}"
        )
    for what, source in (inputs or {}).items():
        if source is not None and same_file(path, source):
            raise InputError(
                f"{where}: is {what} this command reads ({source}); an output never replaces "
                f"an input, expected another file name such as {example}"
            )
    return path


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether ``a`` and ``b`` name one file: equal real paths, or (both existing) one inode."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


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


# ----------------------------------------------------------------- what a file is

#: The arrays that make an ``.npz`` file one of dqlqr's kinds.
_NPZ_KINDS = (
    ("a schedule (written by dqlqr plan)", {"P.npy", "xi.npy", "Rinv.npy", "meta.npy"}),
    ("a trace (written by dqlqr simulate --out)", {"q.npy", "qdot.npy", "h.npy", "meta.npy"}),
    ("a reference (.npz of t, x, y, z, qw, qx, qy, qz)", {"t.npy", "x.npy", "qw.npy"}),
)


def what_is(path: str | os.PathLike[str]) -> str:
    """What the file at ``path`` holds, from its content (not its name), for error messages.

    One of dqlqr's kinds (``"a schedule (written by dqlqr plan)"``, ``"a trace ..."``, ``"a
    reference ..."``, ``"a trace CSV ..."``, ``"a scenario (TOML)"``, ``"a URDF (XML)"``), or
    a generic description (``"an .npz archive of other arrays"``, ``"a PNG image"``, ``"a text
    file"``, ``"a binary file"``, ``"a folder"``, ``"an empty file"``).
    """
    import zipfile

    p = Path(path)
    if p.is_dir():
        return "a folder"
    try:
        with open(p, "rb") as f:
            head = f.read(4096)
    except OSError as exc:
        return f"an unreadable file ({exc.strerror or exc})"
    if not head:
        return "an empty file"
    if head.startswith(b"PK\x03\x04"):
        try:
            with zipfile.ZipFile(p) as z:
                names = set(z.namelist())
        except (zipfile.BadZipFile, OSError):
            return "a damaged zip archive (a truncated .npz?)"
        for kind, needs in _NPZ_KINDS:
            if needs <= names:
                return kind
        if names and all(n.endswith(".npy") for n in names):
            return "an .npz archive of other arrays"
        return "a zip archive"
    for magic, kind in (
        (b"\x93NUMPY", "a single .npy array"),
        (b"\x89PNG", "a PNG image"),
        (b"%PDF", "a PDF document"),
        (b"\x1f\x8b", "a gzip archive"),
    ):
        if head.startswith(magic):
            return kind
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:  # not just a character cut at the 4 kB mark
            return "a binary file"
        text = head[: exc.start].decode("utf-8-sig")
    return _text_kind(text)


def _text_kind(text: str) -> str:
    stripped = text.lstrip()
    low = stripped[:512].lower()
    if low.startswith("<?xml") or low.startswith("<robot"):
        return "a URDF (XML)" if "<robot" in text else "an XML file"
    if low.startswith("<!doctype html") or low.startswith("<html"):
        return "an HTML page"
    if low.startswith("<svg") or "<svg" in low[:300]:
        return "an SVG image"
    first = stripped.splitlines()[0] if stripped else ""
    if first.startswith("[") and "]" in first and "=" in text:
        return "a scenario (TOML)"
    if "sigma_min" in first and "qdot_" in first:
        return "a trace CSV (written by dqlqr simulate --csv)"
    if "," in first or ";" in first or "\t" in first:
        return "a CSV text file"
    return "a text file"


def read_npz(
    path: str | os.PathLike[str],
    *,
    label: str,
    kind: str,
    required: Sequence[str],
    error: type[DqlqrError] = InputError,
    hint: str = "",
) -> dict[str, Any]:
    """Every array of the ``.npz`` file at ``path``, loaded, or one ``error`` naming the file.

    The one reader of dqlqr's ``.npz`` files (schedules, traces, sampled references): no pickles
    (``allow_pickle=False``), the file handle always closed, and a one-line error for a file that
    is missing, not a file, unreadable, not an ``.npz`` archive, corrupted or truncated, or
    lacking one of the ``required`` arrays. ``label`` names the file in the messages (e.g.
    ``"schedule file 's.npz'"``), ``kind`` what it should be (``"schedule"``), ``hint`` is added
    to the message of a file lacking arrays (how to write a right one).
    """
    import zipfile
    import zlib

    import numpy as np

    p = Path(path)
    if not p.exists():
        raise error(f"{label} does not exist")
    if not p.is_file():
        raise error(f"{label} is not a file (it is {what_is(p)}); expected a .npz {kind}")
    try:
        # open the file here: np.load leaks its own handle when the zip is unreadable
        with open(p, "rb") as f:
            z = np.load(f, allow_pickle=False)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise error(f"{label} is {what_is(p)}, not an .npz {kind}")
            with z:
                missing = [k for k in required if k not in z.files]
                if missing:
                    what = what_is(p)
                    head = f"{label}: " if kind in what else f"{label} is {what}, not a {kind}: "
                    raise error(
                        f"{head}it lacks the arrays {missing} (has {sorted(z.files)}){hint}"
                    )
                return {k: z[k] for k in z.files}
    except DqlqrError:
        raise
    except PermissionError as exc:
        raise error(f"{label} cannot be read ({exc.strerror})") from None
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, KeyError) as exc:
        raise error(
            f"{label} is not a valid .npz {kind} (corrupted or truncated?): {exc}"
        ) from None
