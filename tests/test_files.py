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


def test_an_output_is_never_an_input_however_spelled(tmp_path):
    ref = tmp_path / "ref.csv"
    ref.write_text("t,x\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.csv").symlink_to("ref.csv")
    os.link(ref, tmp_path / "hard.csv")
    inputs = {"the reference": ref}
    for spelling in (ref, tmp_path / "sub" / ".." / "ref.csv", tmp_path / "link.csv",
                     tmp_path / "hard.csv"):  # fmt: skip
        with pytest.raises(InputError, match="is the reference this command reads"):
            files.check_output_path(spelling, "out.csv", inputs=inputs)
    assert files.check_output_path(tmp_path / "other.csv", inputs=inputs).name == "other.csv"
    with pytest.raises(InputError, match=r"expected a file name ending in \.csv, got \.npz"):
        files.check_output_path(tmp_path / "t.npz", suffixes=(".csv",))
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError, match=r"the output folder .*f is a file, not a folder"):
        files.check_output_path(tmp_path / "f" / "t.npz")
    assert ref.read_text() == "t,x\n"


def test_what_a_file_is_from_its_content(tmp_path):
    import numpy as np

    def kind(name, data):
        path = tmp_path / name
        if isinstance(data, dict):
            np.savez(path, **data)
        else:
            path.write_bytes(data)
        return files.what_is(path)

    zeros = np.zeros(3)
    assert kind("a.npz", {"t": zeros, "P": zeros, "xi": zeros, "Rinv": zeros, "meta": zeros}) \
        == "a schedule (written by dqlqr plan)"  # fmt: skip
    assert kind("b.npz", {"q": zeros, "qdot": zeros, "h": zeros, "meta": zeros}).startswith(
        "a trace"
    )
    assert kind("c.npz", {"t": zeros, "x": zeros, "qw": zeros}).startswith("a reference")
    assert kind("d.npz", {"other": zeros}) == "an .npz archive of other arrays"
    assert kind("e.npy", b"\x93NUMPY\x01\x00") == "a single .npy array"
    assert kind("f.png", b"\x89PNG\r\n\x1a\n") == "a PNG image"
    assert kind("g.urdf", b'<?xml version="1.0"?>\n<robot name="a"/>') == "a URDF (XML)"
    assert kind("h.toml", b'[robot]\nname = "ur5"\n') == "a scenario (TOML)"
    assert kind("i.csv", b"\xef\xbb\xbft,x,y\n0,1,2\n") == "a CSV text file"
    assert (
        kind("j.csv", b"t,q_0,qdot_0,sigma_min\n")
        == "a trace CSV (written by dqlqr simulate --csv)"
    )
    assert kind("k.bin", bytes(range(256))) == "a binary file"
    assert kind("l.txt", b"") == "an empty file"
    assert files.what_is(tmp_path) == "a folder"
    truncated = (tmp_path / "a.npz").read_bytes()[:100]
    assert kind("m.npz", truncated) == "a damaged zip archive (a truncated .npz?)"
