"""Atomic output files: the whole file or the old one, never a partial file or a stray temp."""

from __future__ import annotations

import os
import stat

import pytest

import dqlqr.files as files
from dqlqr.errors import InputError


def test_atomic_write_writes_the_whole_file_with_the_usual_mode(tmp_path):
    out = files.atomic_write_bytes(tmp_path / "a.bin", b"payload")
    assert out.read_bytes() == b"payload"
    assert stat.S_IMODE(os.stat(out).st_mode) == files.file_mode()  # not mkstemp's 0600
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    out = tmp_path / "a.bin"
    out.write_bytes(b"old")

    def write(f):
        f.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        files.atomic_write(out, write)
    assert out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_bad_destinations(tmp_path):
    with pytest.raises(InputError, match=r"output folder .* does not exist"):
        files.atomic_write_bytes(tmp_path / "missing" / "a.bin", b"x")
    with pytest.raises(InputError, match="is a folder"):
        files.atomic_write_bytes(tmp_path, b"x")
    assert list(tmp_path.iterdir()) == []
