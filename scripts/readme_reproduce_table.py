"""Regenerate the README's Table I block from the real ``dqlqr reproduce`` output.

Run: ``python scripts/readme_reproduce_table.py`` (rewrites the block between
``<!-- reproduce-table -->`` and ``<!-- /reproduce-table -->``), or with ``--check`` (exit 1,
and say so, when the README's block is not what the command prints today).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
START, END = "<!-- reproduce-table -->", "<!-- /reproduce-table -->"
COMMAND = ["reproduce", "--quiet"]


def block() -> str:
    """The block's text: the command line and what it prints, as a fenced code block."""
    out = subprocess.run(
        [sys.executable, "-m", "dqlqr_cli.app", *COMMAND],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    ).stdout
    shown = " ".join(["dqlqr", *(a for a in COMMAND if a != "--quiet")])
    return f"{START}\n```\n$ {shown}\n{out.rstrip()}\n```\n{END}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="Compare only; exit 1 if stale.")
    args = parser.parse_args()
    text = README.read_text(encoding="utf-8")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    new = head + block() + tail
    if args.check:
        if new != text:
            print(f"{README}: the Table I block is stale; run {Path(__file__).name}")
            return 1
        return 0
    README.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
