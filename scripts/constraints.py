"""The versions the project is tested with: ``constraints.txt``, written from an environment and
compared with one.

``constraints.txt`` pins every distribution the README's test command installs (the project's
dependencies and its ``test`` and ``dev`` extras, with theirs) and the ``bench`` extra's, as
``pip freeze`` names them. Both
README commands and ``.ci/run`` install with ``-c constraints.txt``, so a fresh machine gets what
CI ran, whatever PyPI serves that day. ``.ci/latest`` installs the newest releases instead and
runs the suite: it says here what moved.

Usage::

    python scripts/constraints.py freeze   # rewrite constraints.txt from this environment
    python scripts/constraints.py diff     # what this environment has that constraints.txt does not

``diff`` prints one line per distribution whose version differs (``name pinned -> installed``),
and those installed but not pinned or pinned but not installed; it exits 0 either way (moving is
news, not a failure: the tests say whether it matters).
"""

from __future__ import annotations

import os
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONSTRAINTS = ROOT / "constraints.txt"
HEADER = """\
# The versions the test suite runs with (Python 3.11, Linux x86_64): both README commands and
# .ci/run install with `-c constraints.txt`, so a fresh machine gets what CI ran.
# Rewritten by `python scripts/constraints.py freeze` in a venv made by the README's test
# command (and `pip install -e ".[bench]"` for the benchmarks' peers) without `-c`;
# `.ci/latest` runs the suite on the newest releases and says what moved.
"""
# installers and the project itself: never pinned here
SKIP = {"pip", "setuptools", "wheel", "dqlqr"}


def canonical(name: str) -> str:
    """A distribution's name as pip compares them (PEP 503)."""
    return name.lower().replace("_", "-").replace(".", "-")


def installed() -> dict[str, str]:
    """``{canonical name: version}`` of this environment's distributions but :data:`SKIP`."""
    out: dict[str, str] = {}
    for dist in metadata.distributions():
        name = dist.metadata["Name"]
        if name and canonical(name) not in SKIP:
            out[canonical(name)] = dist.version
    return out


def pinned(path: Path = CONSTRAINTS) -> dict[str, str]:
    """``{canonical name: version}`` of the ``name==version`` lines of ``path``."""
    out: dict[str, str] = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        if not sep:
            raise SystemExit(f"{path}: {raw!r}: expected a name==version line")
        out[canonical(name.strip())] = version.strip()
    return out


def freeze() -> None:
    """Rewrite :data:`CONSTRAINTS` from this environment (a temporary file, renamed)."""
    lines = [f"{name}=={version}" for name, version in sorted(installed().items())]
    tmp = CONSTRAINTS.with_suffix(".txt.tmp")
    tmp.write_text(HEADER + "\n".join(lines) + "\n")
    os.replace(tmp, CONSTRAINTS)
    print(f"{CONSTRAINTS.name}: {len(lines)} distributions pinned")


def diff() -> list[str]:
    """The lines ``diff`` prints: moved, new and gone distributions."""
    have, pins = installed(), pinned()
    moved = [
        f"{n} {pins[n]} -> {have[n]}" for n in sorted(have) if n in pins and pins[n] != have[n]
    ]
    new = [f"{n} (not pinned) {have[n]}" for n in sorted(have) if n not in pins]
    gone = [f"{n} {pins[n]} (not installed)" for n in sorted(pins) if n not in have]
    return moved + new + gone


def main(argv: list[str]) -> int:
    if argv == ["freeze"]:
        freeze()
        return 0
    if argv == ["diff"]:
        lines = diff()
        print(f"against {CONSTRAINTS.name}: {len(lines) or 'nothing'} moved")
        for line in lines:
            print(f"  {line}")
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    if os.environ.get("VIRTUAL_ENV") is None and sys.prefix == sys.base_prefix:
        print("warning: not in a venv: this reads the system's packages", file=sys.stderr)
    raise SystemExit(main(sys.argv[1:]))
