"""Figures: the paper's panels written as images, atomically, with no pyplot state."""

from __future__ import annotations

import re
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from dqlqr import dualquat as dq
from dqlqr.errors import InputError
from dqlqr.viz import figures


def helix_trace(lag: float = 0.0, controller: dict[str, Any] | None = None) -> Any:
    """A Trace-like namespace: the tool circles a point and turns, ``lag`` seconds behind."""
    t = np.linspace(0.0, 2.0, 201)

    def pose(time_s: np.ndarray) -> np.ndarray:
        angle = 0.5 * np.sin(np.pi * time_s)
        axis = np.stack([np.cos(np.pi * time_s), np.sin(np.pi * time_s), np.full_like(time_s, 2)])
        axis /= np.linalg.norm(axis, axis=0)
        r = np.concatenate([np.cos(angle / 2)[None], np.sin(angle / 2) * axis]).T
        p = np.stack(
            [1 + 0.1 * np.cos(np.pi * time_s), 0.1 * np.sin(np.pi * time_s), 1 + 0 * time_s]
        )
        return dq.from_pose(r, p.T)

    h, h_d = pose(t - lag), pose(t)
    return types.SimpleNamespace(
        t=t,
        h=h,
        h_d=h_d,
        u=np.gradient(h, t, axis=0),
        meta={"controller": controller or {"kind": "k", "k": 10.0}},
    )


def blue_pixels(path: Path) -> int:
    """Pixels close to matplotlib's first colour C0 (31, 119, 180): the first trace is drawn."""
    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=int)
    return int(np.sum(np.abs(rgb - [31, 119, 180]).sum(axis=2) < 60))


def test_plot_trace_writes_the_panels_as_png(tmp_path: Path) -> None:
    had_pyplot = "matplotlib.pyplot" in sys.modules
    out = figures.plot_trace(
        {"lagging": helix_trace(0.2), "on time": helix_trace(0.0)}, tmp_path / "fig.png"
    )
    assert out == tmp_path / "fig.png"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]  # no temp file left
    assert out.stat().st_size > 50_000
    with Image.open(out) as im:
        assert im.format == "PNG"
        assert im.size == (1500, 850)  # FIGSIZE * DPI
        rgb = np.asarray(im.convert("RGB"), dtype=np.uint32).reshape(-1, 3)
    colours = np.unique(rgb @ np.array([1 << 16, 1 << 8, 1], dtype=np.uint32)).size
    assert colours > 200  # curves, text, the 3D box: not a blank canvas
    assert blue_pixels(out) > 2000
    # no pyplot figure manager was involved (nor imported, unless someone else did)
    if had_pyplot:
        import matplotlib.pyplot as plt

        assert plt.get_fignums() == []
    else:
        assert "matplotlib.pyplot" not in sys.modules


def test_figure_size_and_formats_follow_the_arguments(tmp_path: Path) -> None:
    out = figures.plot_trace(helix_trace(), tmp_path / "small.png", figsize=(8, 5), dpi=80)
    with Image.open(out) as im:
        assert im.size == (640, 400)
    svg = figures.plot_trace([helix_trace()], tmp_path / "fig.svg")
    assert svg.read_text().lstrip().startswith("<?xml")


def test_figure1_and_figure2_carry_the_papers_titles_and_labels(tmp_path: Path) -> None:
    lqr = [
        helix_trace(lag, {"kind": "lqr", "weights": {"s": 0.0, "q": 1.0, "r": r}})
        for lag, r in ((0.3, 0.1), (0.2, 0.05), (0.05, 0.001))
    ]
    labels = [figures.trace_label(tr, "?") for tr in lqr]
    assert labels == ["LQR r=0.1", "LQR r=0.05", "LQR r=0.001"]
    one = figures.figure1(lqr, tmp_path / "fig1.svg")
    two = figures.figure2(
        lqr[2],
        helix_trace(0.1, {"kind": "k", "k": 10.0}),
        helix_trace(0.0, {"kind": "kff", "k": 10.0}),
        tmp_path / "fig2.svg",
    )
    text_one, text_two = one.read_text(), two.read_text()
    assert "Fig. 1." in text_one and "Fig. 2." in text_two
    for label in ("LQR r=0.05", "reference"):
        assert label in text_one
    for label in ("LQR r=0.001", "K k=10", "K+FF k=10", "control effort"):
        assert label in text_two


def test_orientation_is_drawn_on_the_side_of_the_reference() -> None:
    trace = helix_trace(0.1)
    flipped = types.SimpleNamespace(**{**vars(trace), "h": -trace.h})
    drawn = figures.panel_arrays("flipped", flipped)
    np.testing.assert_allclose(drawn["r"], figures.panel_arrays("as is", trace)["r"])
    assert np.sum(drawn["r"] * drawn["r_d"]) > 0
    np.testing.assert_allclose(drawn["u"], np.linalg.norm(trace.u, axis=1))


def test_missing_folder_and_bad_inputs_are_input_errors(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    with pytest.raises(InputError, match=re.escape(str(missing))):
        figures.plot_trace(helix_trace(), missing / "fig.png")
    with pytest.raises(InputError, match=r"\.png, \.pdf, \.svg"):
        figures.plot_trace(helix_trace(), tmp_path / "fig.jpg")
    bad = types.SimpleNamespace(**{**vars(helix_trace()), "u": np.zeros((3, 8))})
    with pytest.raises(InputError, match=r"u must have shape \(201, 8\)"):
        figures.plot_trace({"bad": bad}, tmp_path / "fig.png")
    with pytest.raises(InputError, match="nothing to plot"):
        figures.plot_trace({}, tmp_path / "fig.png")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "fig.png"
    out.write_bytes(b"old")

    def fail(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    import dqlqr.files

    monkeypatch.setattr(dqlqr.files.os, "replace", fail)
    with pytest.raises(OSError, match="No space"):
        figures.plot_trace(helix_trace(), out, figsize=(6, 4), dpi=50)
    assert out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_a_dynamic_run_adds_the_torque_panel(tmp_path) -> None:
    """On the dynamic plant the figure draws ``max_i |tau_i| / effort_i`` from the trace's own
    records and the URDF's efforts (the kinematic run has no such panel)."""
    import dqlqr
    from dqlqr.loop import DynamicPlant
    from dqlqr.trajectory import ConstantTrajectory

    ur5 = dqlqr.load_robot("ur5")
    q0 = np.array([0.0, -1.2, 1.6, -1.9, -1.57, 0.3])
    hold = ConstantTrajectory(ur5.pose(q0 + 0.05))
    k = dqlqr.ProportionalController(5.0)
    dyn = dqlqr.simulate(ur5, q0, hold, k, 0.05, 0.001, plant=DynamicPlant())
    arrays = figures.panel_arrays("dyn", dyn)
    effort = np.asarray(ur5.model.effortLimit)
    np.testing.assert_allclose(
        arrays["tau"], np.max(np.abs(dyn.records["tau"]) / effort, axis=1), rtol=1e-15
    )
    svg = figures.plot_trace({"dynamic": dyn}, tmp_path / "dyn.svg").read_text()
    assert "joint torques" in svg
    kin = dqlqr.simulate(ur5, q0, hold, k, 0.05, 0.001)
    assert "tau" not in figures.panel_arrays("kin", kin)
    assert "joint torques" not in figures.plot_trace(kin, tmp_path / "kin.svg").read_text()
