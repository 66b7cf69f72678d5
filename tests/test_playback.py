"""meshcat playback: the scene's contents, the offline HTML file, and the live server's lifecycle.

Scene tests record the commands a ``meshcat.Visualizer`` sends (no server); the HTML and
server tests start real meshcat servers on loopback and check that none is left behind.
"""

from __future__ import annotations

import base64
import dataclasses
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import textwrap
import time
import types
import urllib.request
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dqlqr import dualquat as dq
from dqlqr.errors import InputError
from dqlqr.robot import load_robot
from dqlqr.viz import playback

with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import umsgpack

THETA0 = np.array([0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0])
LINUX = sys.platform.startswith("linux")


def stand_in_trace(robot: Any, *, horizon: float = 1.0, step: float = 0.01) -> Any:
    """A Trace-like namespace: the arm swings its base; the reference leads it by 0.3 s."""
    t = np.arange(round(horizon / step) + 1) * step
    q0 = robot.home if robot.home is not None else robot.neutral()
    amplitude = np.array([1.0, 0.3, 0.3, 0.5, 0.5, 0.5])[: robot.nq]

    def motion(time_s: np.ndarray) -> np.ndarray:
        return q0 + np.sin(np.pi * time_s)[:, None] * amplitude

    q, q_d = motion(t), motion(t + 0.3)
    h = dq.align_sign(np.array([robot.pose(x) for x in q]))
    h_d = dq.align_sign(np.array([robot.pose(x) for x in q_d]), h[0])
    return types.SimpleNamespace(
        t=t,
        q=q,
        qdot=np.gradient(q, step, axis=0),
        h=h,
        h_d=h_d,
        e=h_d - h,
        u=np.gradient(h, step, axis=0),
        sigma_min=np.ones_like(t),
        meta={"robot": robot.spec(), "controller": {"kind": "k", "k": 10.0}},
    )


class RecordingWindow:
    """Stands in for meshcat's ``ViewerWindow``: keeps every command instead of sending it."""

    def __init__(self) -> None:
        self.commands: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        self.commands.append(command.lower())


def recording_visualizer() -> tuple[Any, RecordingWindow]:
    window = RecordingWindow()
    return meshcat.Visualizer(window=window), window


def by_type(commands: list[dict[str, Any]], kind: str) -> list[dict[str, Any]]:
    return [c for c in commands if c["type"] == kind]


def clips(window: RecordingWindow) -> dict[str, dict[str, Any]]:
    """``{node path: {track name: keys}}`` of the one animation sent."""
    (anim,) = by_type(window.commands, "set_animation")
    out = {}
    for a in anim["animations"]:
        out[a["path"]] = {tr["name"]: tr["keys"] for tr in a["clip"]["tracks"]}
        out[a["path"]]["fps"] = a["clip"]["fps"]
    return out


def meshcat_servers(parent: int | None = None) -> set[int]:
    """Pids of the running meshcat servers started by ``parent`` (default: this process)."""
    parent = os.getpid() if parent is None else parent
    pids = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        state, ppid = fields[0], int(fields[1])
        if b"ZMQWebSocketBridge" in cmdline and state != "Z" and ppid == parent:
            pids.add(int(entry.name))
    return pids


def gone(pid: int, timeout: float = 5.0) -> bool:
    """Whether process ``pid`` has exited (and is not a zombie) within ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return True
        if state == "Z":
            return True
        time.sleep(0.05)
    return False


@pytest.fixture(scope="module")
def comau() -> Any:
    return load_robot("comau_smart_six")


@pytest.fixture(scope="module")
def trace(comau: Any) -> Any:
    return stand_in_trace(comau)


# ------------------------------------------------------------------------------ scene


def test_scene_draws_robot_paths_frames_and_camera(comau: Any, trace: Any) -> None:
    vis, window = recording_visualizer()
    scene = playback.build_scene(vis, comau, trace)

    objects = {c["path"]: c["object"] for c in by_type(window.commands, "set_object")}
    visuals = [p for p in objects if p.startswith("/meshcat/robot/visuals/")]
    assert len(visuals) == comau.visual_model.ngeoms
    for node, points in (
        (playback.DESIRED_PATH_NODE, dq.translation(trace.h_d)),
        (playback.ACTUAL_PATH_NODE, dq.translation(trace.h)),
    ):
        obj = objects[f"/meshcat/{node}"]
        assert obj["object"]["type"] == "Line"
        (geometry,) = obj["geometries"]
        position = geometry["data"]["attributes"]["position"]
        drawn = np.frombuffer(position["array"].data, dtype=np.float32).reshape(-1, 3)
        np.testing.assert_allclose(drawn, points, atol=1e-6)
    for node in (playback.DESIRED_FRAME_NODE, playback.ACTUAL_FRAME_NODE):
        assert objects[f"/meshcat/{node}"]["object"]["type"] == "LineSegments"

    # the world is shifted so the camera (which aims at the origin) looks at the task centre
    transforms = {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T
        for c in window.commands
        if c["type"] == "set_transform"
    }
    for node in ("/meshcat", "/Grid", "/Axes"):
        np.testing.assert_allclose(transforms[node][:3, 3], -scene.center)
    points = np.concatenate([dq.translation(trace.h), dq.translation(trace.h_d)])
    assert np.all(scene.center >= points.min(axis=0) - 1.0)
    (camera,) = [
        c
        for c in by_type(window.commands, "set_property")
        if c["path"] == "/Cameras/default/rotated/<object>"
    ]
    assert camera["property"] == "position"
    x, y_up, minus_y = camera["value"]
    assert 1.0 < math.hypot(x, y_up, minus_y) < 10.0
    assert y_up > 0  # the camera looks down on the task


def test_animation_is_real_time_and_follows_the_trace(comau: Any, trace: Any) -> None:
    vis, window = recording_visualizer()
    scene = playback.build_scene(vis, comau, trace, fps=25.0)
    animated = clips(window)
    assert set(animated) == {f"/meshcat/{n}" for n in scene.animated}

    # step 0.01 s at 25 fps: every 4th sample, 1 s of trace lasts 1 s of animation
    idx = np.arange(0, len(trace.t), 4)
    np.testing.assert_allclose(scene.times, trace.t[idx])
    assert scene.fps == pytest.approx(25.0)
    tool = animated[f"/meshcat/{playback.ACTUAL_FRAME_NODE}"]
    target = animated[f"/meshcat/{playback.DESIRED_FRAME_NODE}"]
    key_times = np.array([k["time"] for k in tool[".position"]]) / tool["fps"]
    np.testing.assert_allclose(key_times, trace.t[idx], atol=1e-9)
    tool_positions = np.array([k["value"] for k in tool[".position"]])
    np.testing.assert_allclose(tool_positions, dq.translation(trace.h[idx]), atol=1e-9)
    np.testing.assert_allclose(
        np.array([k["value"] for k in target[".position"]]),
        dq.translation(trace.h_d[idx]),
        atol=1e-9,
    )

    # the tool's visual moves rigidly with the tool frame: a constant, non-zero offset in the
    # tool frame whatever q is; the base's visual does not move at all
    tool_visual = animated["/meshcat/robot/visuals/tool_0"]
    p_tool = np.array([k["value"] for k in tool_visual[".position"]])
    R = dq.to_matrix(trace.h[idx])[:, :3, :3]
    offset = np.einsum("kji,kj->ki", R, p_tool - tool_positions)
    np.testing.assert_allclose(offset - offset[0], 0.0, atol=1e-9)
    assert np.linalg.norm(offset[0]) > 0.01
    assert np.ptp(p_tool, axis=0).max() > 0.3  # and it really moves
    base_visual = animated["/meshcat/robot/visuals/base_link_0"]
    base = np.array([k["value"] for k in base_visual[".position"]])
    np.testing.assert_allclose(base, np.tile([0.0, 0.0, 0.2], (len(idx), 1)), atol=1e-12)

    (anim,) = by_type(window.commands, "set_animation")
    assert anim["options"] == {"play": True, "repetitions": math.inf}


def test_decimates_a_1khz_trace_to_about_the_frame_rate(comau: Any) -> None:
    trace = stand_in_trace(comau, horizon=0.5, step=0.001)
    vis, _ = recording_visualizer()
    scene = playback.build_scene(vis, comau, trace, fps=30.0)
    # stride round(1000/30) = 33: samples 0, 33, ..., 495 and the last one, 500
    assert scene.fps == pytest.approx(1000 / 33)
    np.testing.assert_allclose(scene.times[:-1], np.arange(0, 500, 33) * 0.001)
    assert scene.times[-1] == pytest.approx(0.5)
    assert scene.duration == pytest.approx(0.5)


def test_robot_without_visuals_is_drawn_as_joint_frames(comau: Any, trace: Any) -> None:
    bare = dataclasses.replace(comau, visual_model=None, collision_model=None)
    vis, window = recording_visualizer()
    scene = playback.build_scene(vis, bare, trace)
    frames = [f"robot/frames/{name}" for name in bare.joint_names]
    assert set(frames) <= set(scene.animated)
    objects = {c["path"] for c in by_type(window.commands, "set_object")}
    assert not any("/visuals/" in p for p in objects)
    assert {f"/meshcat/{f}" for f in frames} <= set(clips(window))


def test_robot_defaults_to_the_one_in_the_trace_meta(trace: Any) -> None:
    vis, window = recording_visualizer()
    playback.build_scene(vis, None, trace)
    assert any("/robot/visuals/" in c["path"] for c in by_type(window.commands, "set_object"))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"q": np.zeros((3, 6))}, r"trace\.q: expected shape \(101, 6\)"),
        ({"h": np.zeros((101, 7))}, r"trace\.h: expected shape \(101, 8\)"),
        ({"t": np.zeros((0,))}, r"trace\.t: expected a non-empty vector"),
    ],
)
def test_bad_trace_is_an_input_error(comau: Any, trace: Any, change: dict, message: str) -> None:
    bad = types.SimpleNamespace(**{**vars(trace), **change})
    with pytest.raises(InputError, match=message):
        playback.build_scene(recording_visualizer()[0], comau, bad)


def test_bad_fps_and_missing_robot_are_input_errors(comau: Any, trace: Any) -> None:
    with pytest.raises(InputError, match="fps"):
        playback.build_scene(recording_visualizer()[0], comau, trace, fps=0)
    anonymous = types.SimpleNamespace(**{**vars(trace), "meta": {}})
    with pytest.raises(InputError, match="robot"):
        playback.build_scene(recording_visualizer()[0], None, anonymous)


# ------------------------------------------------------------------------------ offline HTML


def embedded_commands(html: str) -> list[dict[str, Any]]:
    """The meshcat commands a static page replays: base64 msgpack inside ``fetch(data:...)``."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.mark.skipif(not LINUX, reason="checks for leftover processes through /proc")
def test_write_html_is_self_contained_and_holds_the_animation(
    comau: Any, trace: Any, tmp_path: Path
) -> None:
    before = meshcat_servers()
    out = playback.write_html(tmp_path / "play.html", comau, trace)
    assert out == tmp_path / "play.html"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["play.html"]  # no temp file left
    assert meshcat_servers() == before  # the server started for it is gone

    html = out.read_text(encoding="utf-8")
    assert html.lstrip().startswith("<!DOCTYPE html>")
    assert not re.search(r"<script[^>]*\bsrc\s*=", html)  # every script is inline
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']https?://", html)
    assert "new MeshCat.Viewer" in html
    commands = embedded_commands(html)
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    paths = {a["path"] for a in anim["animations"]}
    assert f"/meshcat/{playback.ACTUAL_FRAME_NODE}" in paths
    assert sum("/robot/visuals/" in p for p in paths) == comau.visual_model.ngeoms
    drawn = {c["path"] for c in commands if c["type"] == "set_object"}
    assert f"/meshcat/{playback.DESIRED_PATH_NODE}" in drawn


def test_write_html_into_a_missing_folder_names_it(comau: Any, trace: Any, tmp_path: Path) -> None:
    missing = tmp_path / "no" / "such"
    with pytest.raises(InputError, match=re.escape(str(missing))):
        playback.write_html(missing / "play.html", comau, trace)


def test_write_html_keeps_the_old_file_when_writing_fails(
    comau: Any, trace: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "play.html"
    out.write_text("old")
    monkeypatch.setattr(playback, "render_html", lambda *a, **k: "new")

    def fail(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    import dqlqr.files

    monkeypatch.setattr(dqlqr.files.os, "replace", fail)
    with pytest.raises(OSError, match="No space"):
        playback.write_html(out, comau, trace)
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["play.html"]


# ------------------------------------------------------------------------------ live server


async def _scene_over_websocket(port: int, timeout: float = 10.0) -> list[dict[str, Any]]:
    """What a browser gets on connecting: the server replays its scene tree over the websocket."""
    import asyncio

    from tornado.websocket import websocket_connect

    conn = await asyncio.wait_for(websocket_connect(f"ws://{playback.HOST}:{port}/"), timeout)
    received: list[dict[str, Any]] = []
    try:
        while True:
            try:
                message = await asyncio.wait_for(conn.read_message(), 1.0)
            except TimeoutError:
                break  # the replay is done
            if message is None:
                break
            assert isinstance(message, bytes), "meshcat sends binary frames"
            received.append(umsgpack.unpackb(message))
    finally:
        conn.close()
    return received


@pytest.mark.skipif(not LINUX, reason="checks the server process through /proc")
def test_live_viewer_serves_the_page_and_the_scene_then_leaves_nothing(
    comau: Any, trace: Any
) -> None:
    import asyncio

    with playback.viewer() as live:
        pid = live.pid
        assert pid in meshcat_servers()
        assert live.url.startswith(f"http://{playback.HOST}:")
        scene = playback.build_scene(live.vis, comau, trace)
        with urllib.request.urlopen(live.url, timeout=10) as response:
            assert response.status == 200
            page = response.read().decode("utf-8")
        assert "main.min.js" in page  # meshcat's viewer page
        assert live.port is not None
        received = asyncio.run(_scene_over_websocket(live.port))
    assert pid is not None and gone(pid)
    assert pid not in meshcat_servers()

    (anim,) = [m for m in received if m["type"] == "set_animation"]
    assert {a["path"] for a in anim["animations"]} == {f"/meshcat/{n}" for n in scene.animated}
    drawn = {m["path"] for m in received if m["type"] == "set_object"}
    assert sum("/robot/visuals/" in p for p in drawn) == comau.visual_model.ngeoms


@pytest.mark.skipif(not LINUX, reason="checks the server process through /proc")
def test_busy_port_is_a_clear_error_and_port_none_picks_another() -> None:
    with socket.socket() as sock:
        sock.bind((playback.HOST, 0))
        sock.listen()
        busy = sock.getsockname()[1]
        before = meshcat_servers()
        with pytest.raises(InputError, match=f"port {busy} on 127.0.0.1 is already in use"):
            playback.LiveViewer(port=busy).start()
        assert meshcat_servers() == before
        with playback.viewer() as first, playback.viewer() as second:
            assert first.port != second.port
            with pytest.raises(InputError, match="already in use"):
                playback.LiveViewer(port=first.port).start()
            with urllib.request.urlopen(second.url, timeout=10) as response:
                assert response.status == 200
        assert meshcat_servers() == before
    with pytest.raises(InputError, match="port"):
        playback.LiveViewer(port=70000)


SERVE = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {tests!r})
    from test_playback import stand_in_trace
    from dqlqr.robot import load_robot
    from dqlqr.viz import playback
    robot = load_robot("comau_smart_six")
    playback.serve(robot, stand_in_trace(robot, horizon=0.5, step=0.05))
    print("stopped", flush=True)
    """
)


@pytest.mark.skipif(not LINUX, reason="signals and /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_serve_runs_until_interrupted_and_stops_its_server(sig: signal.Signals) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", SERVE.format(tests=str(Path(__file__).parent))],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 30)
        assert ready, "serve printed no URL within 30 s"
        line = proc.stdout.readline()
        match = re.search(r"(http://127\.0\.0\.1:\d+/static/)", line)
        assert match, f"no URL in {line!r}; stderr: {proc.stderr.read() if proc.stderr else ''}"
        with urllib.request.urlopen(match.group(1), timeout=10) as response:
            assert response.status == 200
        (server,) = meshcat_servers(parent=proc.pid)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped" in out
    assert gone(server)


ORPHAN = textwrap.dedent(
    """
    import os
    from dqlqr.viz import playback
    live = playback.LiveViewer().start()
    print(live.pid, flush=True)
    os._exit(1)  # no clean-up at all: a crash
    """
)


@pytest.mark.skipif(not LINUX, reason="checks the server process through /proc")
def test_a_server_whose_parent_crashed_stops_by_itself() -> None:
    out = subprocess.run([sys.executable, "-c", ORPHAN], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, out.stderr
    server = int(out.stdout.strip())
    assert gone(server, timeout=10.0)


def test_import_stays_light() -> None:
    code = (
        "import sys; import dqlqr; before = set(sys.modules); "
        "import dqlqr.viz.playback, dqlqr.viz.figures; "
        "print(sorted(m for m in set(sys.modules) - before "
        "if m.split('.')[0] in ('meshcat', 'matplotlib', 'zmq', 'tornado')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.skipif(not LINUX, reason="checks for leftover processes through /proc")
def test_no_server_is_left_running_by_this_module() -> None:
    assert meshcat_servers() == set()
