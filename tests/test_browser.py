"""The offline HTML in a real browser: headless Chromium renders the arm, and the arm moves.

The page written by ``write_html`` is rendered as is (to check that it plays by itself) and
in variants with a script appended that pauses the animation at a given time (meshcat's own
``animator.seek``) and, for a baseline, hides the robot. Pixels that change when the robot is
hidden are the robot; the robot region must change between two moments of the animation.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from dqlqr.robot import load_robot
from dqlqr.viz import playback

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="needs Chromium for headless screenshots (apt-get install chromium)"
)

# headless flags that render WebGL in software and keep Chromium off the (closed) network
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
]
TIMEOUT_S = 60
PIXEL_DIFF = 40  # a channel difference that is drawing, not antialiasing noise

# Pause at time T (re-applied every 200 ms, so a late command cannot undo it) and report the
# animation's state in a DOM attribute that --dump-dom prints.
SEEK = """<script>
(function () {
  var T = %(time)s, ROBOT = %(robot)s;
  function apply() {
    var a = viewer.animator;
    if (a.actions.length === 0) { setTimeout(apply, 50); return; }
    a.pause();
    a.seek(T);
    viewer.set_property(["meshcat", "robot"], "visible", ROBOT);
    viewer.set_dirty();
    document.body.setAttribute("data-dqlqr", JSON.stringify({
      actions: a.actions.length, duration: a.duration,
      time: Math.max.apply(null, a.actions.map(function (x) { return x.time; }))}));
    setTimeout(apply, 200);
  }
  apply();
})();
</script>"""
PROBE = """<script>
setTimeout(function () {
  var a = viewer.animator;
  document.body.setAttribute("data-dqlqr", JSON.stringify({
    playing: a.playing, actions: a.actions.length,
    time: a.actions.length ? a.actions[0].time : null}));
}, 1000);
</script>"""


def with_script(html: str, script: str) -> str:
    at = html.rindex("</body>")
    return html[:at] + script + html[at:]


def render(
    pages: dict[str, Path], out: Path, *, size: tuple[int, int] = (1024, 768), budget_ms: int = 3000
) -> dict[str, tuple[np.ndarray, dict[str, Any]]]:
    """Screenshot and DOM state of each page, one Chromium each (run side by side)."""
    assert CHROMIUM is not None
    runs = {}
    profiles = []
    for name, page in pages.items():
        profile = tempfile.mkdtemp(prefix="dqlqr-chromium-")
        profiles.append(profile)
        cmd = [
            CHROMIUM,
            *FLAGS,
            f"--user-data-dir={profile}",
            f"--screenshot={out / (name + '.png')}",
            f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={budget_ms}",
            "--dump-dom",
            page.as_uri(),
        ]
        # the DOM dump holds the whole page (megabytes): a file, not a pipe, takes it
        with open(out / f"{name}.dom", "wb") as dump:
            runs[name] = subprocess.Popen(cmd, stdout=dump, stderr=subprocess.DEVNULL)
    results = {}
    try:
        for name, proc in runs.items():
            proc.wait(timeout=TIMEOUT_S)
            dom = (out / f"{name}.dom").read_text(encoding="utf-8", errors="replace")
            found = re.search(r'data-dqlqr="([^"]*)"', dom)
            assert found, f"{name}: the page did not report its animation state"
            state = json.loads(found.group(1).replace("&quot;", '"'))
            with Image.open(out / f"{name}.png") as im:
                results[name] = (np.asarray(im.convert("RGB"), dtype=np.int16), state)
    finally:
        for proc in runs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for profile in profiles:
            shutil.rmtree(profile, ignore_errors=True)
    return results


def drawn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pixels where two screenshots differ."""
    return np.abs(a - b).max(axis=2) > PIXEL_DIFF


@pytest.fixture(scope="module")
def shots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from test_playback import stand_in_trace

    robot = load_robot("comau_smart_six")
    trace = stand_in_trace(robot, horizon=1.0, step=0.01)  # the base swings 1 rad by t = 0.5 s
    folder = tmp_path_factory.mktemp("browser")
    html = playback.write_html(folder / "play.html", robot, trace).read_text(encoding="utf-8")
    pages = {}
    for name, time_s, visible in (
        ("empty_0", 0.0, False),
        ("robot_0", 0.0, True),
        ("robot_half", 0.5, True),
    ):
        page = folder / f"{name}.html"
        script = SEEK % {"time": json.dumps(time_s), "robot": json.dumps(visible)}
        page.write_text(with_script(html, script), encoding="utf-8")
        pages[name] = page
    probe = folder / "probe.html"
    probe.write_text(with_script(html, PROBE), encoding="utf-8")
    # a playing animation renders every frame (software WebGL): keep that page small and short
    results = render({"as_written": probe}, folder, size=(320, 240), budget_ms=2000)
    # the paused pages: a longer virtual-time budget, so that a slow software-WebGL frame after
    # the last seek is drawn before the screenshot (on a loaded machine the frame at 3 s
    # could still show t = 0)
    results.update(render(pages, folder, budget_ms=6000))
    return {"results": results, "ngeoms": robot.visual_model.ngeoms}


def test_the_page_plays_the_animation_by_itself(shots: dict[str, Any]) -> None:
    image, state = shots["results"]["as_written"]
    assert state["playing"] is True
    assert state["actions"] == shots["ngeoms"] + 2  # every visual, and the two tool triads
    assert state["time"] > 0.0
    assert image.shape == (240, 320, 3)


def test_the_robot_is_drawn(shots: dict[str, Any]) -> None:
    results = shots["results"]
    empty, state_empty = results["empty_0"]
    robot, state = results["robot_0"]
    assert state["time"] == 0.0 and state_empty["time"] == 0.0
    assert state["duration"] == pytest.approx(1.0, abs=1e-3)
    robot_pixels = drawn(robot, empty)
    assert robot_pixels.mean() > 0.02, "hiding the robot changes (almost) nothing"
    # and the page is not blank: the background gradient and the grid are there
    assert np.ptp(empty.reshape(-1, 3), axis=0).max() > 50


def test_the_robot_moves_between_two_moments(shots: dict[str, Any]) -> None:
    results = shots["results"]
    empty, _ = results["empty_0"]
    start, _ = results["robot_0"]
    later, state = results["robot_half"]
    assert state["time"] == pytest.approx(0.5)
    region = drawn(start, empty)  # where the robot is at t = 0
    changed = drawn(start, later) & region
    assert changed.sum() > 0.3 * region.sum(), "the robot looks the same at t = 0 and 0.5 s"
    # and at t = 0.5 s the robot covers a different part of the image
    region_later = drawn(later, empty)
    overlap = (region & region_later).sum() / (region | region_later).sum()
    assert overlap < 0.8
    assert not math.isnan(overlap)
