r"""Play a trace in meshcat: the arm, the desired and actual tool paths and frames, animated.

A scene (:func:`build_scene`) holds, under the visualizer's root:

- ``robot/visuals/...``: the arm's URDF visuals, loaded by Pinocchio's ``MeshcatVisualizer``
  (an arm without visuals is drawn as one small triad per joint, ``robot/frames/...``);
- ``task/desired_path`` and ``task/actual_path``: the tool positions ``t_d(t_k)`` and
  ``t(t_k)``, translations of ``h_d = r_d + eps (1/2) t_d r_d`` and ``h``, as lines;
- ``task/desired_frame`` and ``task/actual_frame``: triads at the poses ``h_d`` and ``h``;
- a meshcat animation of all of it, the 1 kHz trace decimated to about ``fps`` frames per
  second and played in real time (looping).

The arm shown is the arm as it is: a run on the dynamic plant records the arm's true joints
(``records["q_true"]``) beside the measured ``q`` the controller saw (with the plant's noise);
the true ones are played, and the actual path and frame are their tool's (``measured=True``
plays the measurement instead).

The scene is framed on the task: meshcat 0.3.2 always aims its camera at the world origin, so
the whole world (scene, grid and axes) is shifted to put the centre of the task there (the
grid keeps its own rotation into the floor plane ``z = 0``, under the arm's base), and the
camera sits back far enough to see the arm's links, both paths and the frames.

:class:`LiveViewer` runs a meshcat server on loopback as a child process; :func:`serve` plays
a trace there until Ctrl-C, :func:`write_html` saves one self-contained HTML file that plays
offline in any browser.
"""

from __future__ import annotations

import contextlib
import errno
import math
import queue
import signal
import subprocess
import sys
import threading
import time
import warnings
import weakref
import webbrowser
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError, RunError
from dqlqr.files import atomic_write_bytes, check_output_path

Array = NDArray[np.float64]

#: The interface every meshcat server of this module listens on.
HOST = "127.0.0.1"
#: Target frame rate of the animation (frames per second of trace time).
DEFAULT_FPS = 30.0

ROBOT_NODE = "robot"
DESIRED_PATH_NODE = "task/desired_path"
ACTUAL_PATH_NODE = "task/actual_path"
DESIRED_FRAME_NODE = "task/desired_frame"
ACTUAL_FRAME_NODE = "task/actual_frame"

DESIRED_COLOR = 0xE6194B  # red: the reference
ACTUAL_COLOR = 0xFFE119  # yellow: where the tool went (reads on meshcat's blue background)
OBSTACLES_NODE = "world/obstacles"
OBSTACLE_COLOR = 0xF58231  # orange: an obstacle the arm keeps away from
OBSTACLE_SEEN_COLOR = 0xA9A9A9  # grey: one only in the world (avoid = false)
#: The side of the square a plane is drawn as (m).
PLANE_SIZE_M = 1.5
TOOL_TRIAD_M = 0.12
JOINT_TRIAD_M = 0.08
_MAX_LINE_POINTS = 5000
_CAMERA_FOV_DEG = 75.0  # meshcat's default perspective camera
_CAMERA_DIRECTION = np.array([1.0, -1.4, 0.7])  # from the task centre, world axes


@dataclass(frozen=True)
class Scene:
    """What :func:`build_scene` put in the viewer.

    ``robot_node`` is the node of the arm (relative to the visualizer's root), ``animated`` the
    nodes the animation moves, ``times`` the animation's frame times in seconds (from 0),
    ``fps`` its frame rate, ``center`` the world point the camera looks at (m).
    """

    robot_node: str
    animated: tuple[str, ...]
    times: Array
    fps: float
    center: Array

    @property
    def duration(self) -> float:
        """Length of the animation in seconds."""
        return float(self.times[-1])


# ------------------------------------------------------------------------------ scene


def build_scene(
    vis: Any,
    robot: Any,
    trace: Any,
    *,
    fps: float = DEFAULT_FPS,
    loop: bool = True,
    measured: bool = False,
    hulls: bool = False,
) -> Scene:
    """Draw ``trace`` in the meshcat visualizer ``vis`` and set it as an animation.

    Whatever was under ``vis`` is replaced. ``robot`` is a :class:`dqlqr.Robot`, or ``None`` to
    load the one ``trace.meta["robot"]`` describes. ``trace`` needs ``t`` (K,), ``q`` (K, nq),
    ``h`` and ``h_d`` (K, 8). The trace is sampled every ``stride`` steps, ``stride =
    round(1 / (fps step))``, so the animation runs in real time at ``1 / (stride step)`` frames
    per second; ``loop`` repeats it forever, otherwise it plays once. ``measured`` plays the
    measured ``q`` of a dynamic run rather than the arm's (module docstring). ``hulls`` also
    draws the arm's collision model as the constraints see it (convex hulls and primitives,
    :class:`~dqlqr.constraints.collision.ArmGeometry`) under ``world/hulls``.
    """
    mc = _meshcat()
    g = mc.geometry
    import pinocchio as pin

    robot = _resolve_robot(robot, trace)
    t, q, h, h_d = _check_trace(robot, trace)
    q, h = played_joints(robot, trace, q, h, measured=measured)
    fps = _check_fps(fps)
    idx, frame_rate = _frame_indices(t, fps)
    times = t[idx] - t[0]
    model = robot.model
    data = model.createData()

    vis.delete()
    geoms: list[tuple[str, int, Array | None]] = []
    joints: list[tuple[str, int]] = []
    visual_model = robot.visual_model
    visual_data = None
    if visual_model is not None and int(visual_model.ngeoms) > 0:
        from pinocchio.visualize import MeshcatVisualizer

        # no collision model: meshcat would only keep it hidden, in every HTML file
        viz = MeshcatVisualizer(model, None, visual_model)
        viz.initViewer(viewer=vis)
        viz.loadViewerModel(rootNodeName=ROBOT_NODE)
        viz.display(q[0])
        visual_data = viz.visual_data
        for gid, obj in enumerate(visual_model.geometryObjects):
            mesh_scale = np.asarray(obj.meshScale, dtype=float).ravel()
            node = viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)
            geoms.append((node, gid, None if np.allclose(mesh_scale, 1.0) else mesh_scale))
    else:
        pin.forwardKinematics(model, data, q[0])
        for j in range(1, model.njoints):
            node = f"{ROBOT_NODE}/frames/{model.names[j]}"
            vis[node].set_object(_triad(g, JOINT_TRIAD_M))
            vis[node].set_transform(np.asarray(data.oMi[j].homogeneous))
            joints.append((node, j))

    p_d, p = dq.translation(h_d), dq.translation(h)
    line = slice(None, None, max(1, math.ceil(len(t) / _MAX_LINE_POINTS)))
    for node, points, color in (
        (DESIRED_PATH_NODE, p_d, DESIRED_COLOR),
        (ACTUAL_PATH_NODE, p, ACTUAL_COLOR),
    ):
        vis[node].set_object(
            g.Line(
                g.PointsGeometry(np.ascontiguousarray(points[line].T, dtype=np.float32)),
                g.LineBasicMaterial(color=color),
            )
        )
    for obstacle in ((getattr(trace, "meta", None) or {}).get("constraints") or {}).get(
        "obstacles", []
    ):
        _draw_obstacle(g, vis, obstacle)
    hull_nodes = _draw_hulls(g, vis, robot) if hulls else []
    T_d, T = dq.to_matrix(h_d[idx]), dq.to_matrix(h[idx])
    vis[DESIRED_FRAME_NODE].set_object(_triad(g, TOOL_TRIAD_M, opacity=0.6))
    vis[DESIRED_FRAME_NODE].set_transform(T_d[0])
    vis[ACTUAL_FRAME_NODE].set_object(_triad(g, TOOL_TRIAD_M))
    vis[ACTUAL_FRAME_NODE].set_transform(T[0])

    anim = mc.animation.Animation(default_framerate=frame_rate)
    origins = []
    for f, k in enumerate(idx):
        pin.forwardKinematics(model, data, q[k])
        origins.append(np.array([data.oMi[j].translation for j in range(model.njoints)]))
        with anim.at_frame(vis, float(times[f] * frame_rate)) as frame:
            if visual_data is not None:
                pin.updateGeometryPlacements(model, data, visual_model, visual_data)
                origins.append(np.array([m.translation for m in visual_data.oMg]))
                for node, gid, scale in geoms:
                    frame[node].set_transform(np.asarray(visual_data.oMg[gid].homogeneous))
                    if scale is not None:
                        frame[node].set_property("scale", "vector3", scale.tolist())
            for node, j in joints:
                frame[node].set_transform(np.asarray(data.oMi[j].homogeneous))
            for node, j, placement in hull_nodes:
                frame[node].set_transform(np.asarray((data.oMi[j] * placement).homogeneous))
            frame[DESIRED_FRAME_NODE].set_transform(T_d[f])
            frame[ACTUAL_FRAME_NODE].set_transform(T[f])
    vis.set_animation(anim, play=True, repetitions=math.inf if loop else 1)

    center = _frame_camera(vis, np.concatenate([p_d, p, *origins]), pad=_link_pad(visual_model))
    animated = tuple(
        [n for n, _, _ in geoms] + [n for n, _ in joints] + [n for n, _, _ in hull_nodes]
    )
    return Scene(
        robot_node=ROBOT_NODE,
        animated=(*animated, DESIRED_FRAME_NODE, ACTUAL_FRAME_NODE),
        times=times,
        fps=frame_rate,
        center=center,
    )


def _draw_obstacle(g: Any, vis: Any, obstacle: dict[str, Any]) -> None:
    """An obstacle of ``meta["constraints"]["obstacles"]`` under ``obstacles/<name>``: a
    sphere, a plane as a thin square slab (:data:`PLANE_SIZE_M` wide) through its point, a box,
    a cylinder, a capsule (a cylinder and two balls) or a mesh file, translucent; grey when it
    is only in the world (``avoid = false``). The self-collision of ``[collisions]`` has no
    shape of its own (``hulls`` draws the arm's)."""
    color = OBSTACLE_COLOR if obstacle.get("avoid", True) else OBSTACLE_SEEN_COLOR
    material = g.MeshLambertMaterial(color=color, opacity=0.45, transparent=True)
    node = vis[f"{OBSTACLES_NODE}/{obstacle['name']}"]
    T = np.eye(4)
    kind = obstacle["kind"]
    if kind == "sphere":
        node.set_object(g.Sphere(float(obstacle["radius"])), material)
        T[:3, 3] = obstacle["center"]
    elif kind == "plane":
        n = np.asarray(obstacle["normal"], dtype=float)
        node.set_object(g.Box([PLANE_SIZE_M, PLANE_SIZE_M, 0.002]), material)
        # a rotation taking z to the normal
        z = np.array([0.0, 0.0, 1.0])
        axis, c = np.cross(z, n), float(z @ n)
        s = float(np.linalg.norm(axis))
        if s > 1e-12:
            k = axis / s
            K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            T[:3, :3] = np.eye(3) + s * K + (1 - c) * K @ K
        elif c < 0:
            T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = obstacle["point"]
    elif kind in ("box", "cylinder", "capsule", "mesh"):
        T[:3, :3] = np.asarray(obstacle["rotation"], dtype=float)
        T[:3, 3] = obstacle["center"]
        if kind == "box":
            node.set_object(g.Box(list(obstacle["size"])), material)
        elif kind == "mesh":
            path = str(obstacle["path"])
            loader = g.StlMeshGeometry if path.lower().endswith(".stl") else g.ObjMeshGeometry
            node.set_object(loader.from_file(path), material)
            T[:3, :3] *= float(obstacle.get("scale", 1.0))  # R (s v): the file's scale
        else:
            r, length = float(obstacle["radius"]), float(obstacle["length"])
            # meshcat's cylinder is along its y axis: turn it onto the shape's z (its axis)
            Rx = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])
            node["body"].set_object(g.Cylinder(length, r), material)
            node["body"].set_transform(Rx)
            if kind == "capsule":
                for end, sign in (("cap_a", 1.0), ("cap_b", -1.0)):
                    cap = np.eye(4)
                    cap[2, 3] = sign * length / 2
                    node[end].set_object(g.Sphere(r), material)
                    node[end].set_transform(cap)
    else:
        return
    node.set_transform(T)


HULLS_NODE = "world/hulls"
HULL_COLOR = 0x3CB44B  # green: the arm's collision model as the constraints see it


def _draw_hulls(g: Any, vis: Any, robot: Any) -> list[tuple[str, int, Any]]:
    """The arm's collision hulls and primitives under ``world/hulls/<name>``; per node its
    joint and placement in the joint's frame (for the animation), none without a collision
    model."""
    from dqlqr.constraints.collision import ArmGeometry

    try:
        arm = ArmGeometry(robot)
    except InputError:
        return []
    material = g.MeshLambertMaterial(color=HULL_COLOR, opacity=0.35, transparent=True)
    out = []
    for name, _, joint, placement, geom in arm.objects:
        node = vis[f"{HULLS_NODE}/{name}"]
        kind = type(geom).__name__
        if hasattr(geom, "num_polygons"):  # a convex hull
            points = np.array(geom.points())  # (num_points, 3); points(i) is deprecated
            faces = np.array(
                [[geom.polygons(i)[k] for k in range(3)] for i in range(geom.num_polygons)]
            )
            node.set_object(g.TriangularMeshGeometry(points, faces), material)
        elif kind == "Box":
            node.set_object(g.Box((2.0 * np.asarray(geom.halfSide)).tolist()), material)
        elif kind == "Sphere":
            node.set_object(g.Sphere(float(geom.radius)), material)
        else:
            continue
        out.append((f"{HULLS_NODE}/{name}", int(joint), placement))
    return out


def played_joints(
    robot: Any, trace: Any, q: Array, h: Array, *, measured: bool = False
) -> tuple[Array, Array]:
    """The joints to play and their tool poses: the arm's true ``q`` of a dynamic run
    (``records["q_true"]``, poses by the robot's kinematics), else (or with ``measured``) the
    trace's ``q`` and ``h``."""
    true = (getattr(trace, "records", None) or {}).get("q_true")
    if measured or true is None:
        return q, h
    q_true = np.asarray(true, dtype=np.float64)
    if q_true.shape != q.shape or not np.all(np.isfinite(q_true)):
        raise InputError(f"trace.records['q_true']: expected finite {q.shape}, got {q_true.shape}")
    # the trace's h is the measured joints' tool pose, times the drifting base's pose if any:
    # h_true = (h FK(q)^*) FK(q_true) keeps the base and swaps the joints
    fk, fk_true = (np.array([robot.pose(qk) for qk in qs]) for qs in (q, q_true))
    return q_true, dq.mul(dq.mul(h, dq.conj(fk)), fk_true)


def _link_pad(visual_model: Any) -> float:
    """How far a link's mesh may reach past the origins the camera frames (m)."""
    return TOOL_TRIAD_M if visual_model is None else 2 * TOOL_TRIAD_M


#: meshcat's grid (a three.js GridHelper, in its x-z plane) is turned into the floor by this.
_GRID_TO_FLOOR = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)


def _frame_camera(vis: Any, points: Array, pad: float = TOOL_TRIAD_M) -> Array:
    """Shift the world so the task's centre is at the origin and back the camera off to see it
    (``pad``: what the framed points leave out, the meshes' reach past their origins)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.25) + pad
    shift = np.eye(4)
    shift[:3, 3] = -center
    # The camera's orbit controls aim at the world origin whatever the camera node's transform,
    # so move the world (scene, grid, axes) rather than the camera. A transform replaces the
    # node's own: the grid's turn into the floor plane is kept by composing it.
    vis.set_transform(shift)
    vis["/Axes"].set_transform(shift)
    vis["/Grid"].set_transform(shift @ _GRID_TO_FLOOR)
    distance = 1.1 * radius / math.tan(math.radians(_CAMERA_FOV_DEG / 2))
    x, y, z = distance * _CAMERA_DIRECTION / np.linalg.norm(_CAMERA_DIRECTION)
    # meshcat's camera lives in a y-up frame: world (x, y, z) is (x, z, -y) there
    vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])
    return center


def _triad(g: Any, scale: float, opacity: float = 1.0) -> Any:
    """Red, green, blue segments along x, y, z (meshcat's ``triad``, with an opacity)."""
    position = scale * np.array(
        [[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 1]], dtype=np.float32
    )
    color = np.array(
        [[1, 0, 0], [1, 0.6, 0], [0, 1, 0], [0.6, 1, 0], [0, 0, 1], [0, 0.6, 1]], dtype=np.float32
    )
    return g.LineSegments(
        g.PointsGeometry(position=position.T, color=color.T),
        g.LineBasicMaterial(vertexColors=True, opacity=opacity),
    )


def _frame_indices(t: Array, fps: float) -> tuple[NDArray[np.intp], float]:
    """Every ``stride``-th sample (and the last), and the real-time frame rate that gives."""
    if len(t) == 1:
        return np.zeros(1, dtype=np.intp), fps
    step = float(np.median(np.diff(t)))
    stride = max(1, round(1.0 / (fps * step)))
    idx = np.arange(0, len(t), stride)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    return idx, 1.0 / (stride * step)


def _check_fps(fps: float) -> float:
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise InputError(f"fps: expected a frame rate > 0 (frames per second), got {fps!r}")
    return float(fps)


def _resolve_robot(robot: Any, trace: Any) -> Any:
    if robot is not None:
        return robot
    from dqlqr.robot import robot_from_spec

    spec = (getattr(trace, "meta", None) or {}).get("robot")
    if not spec:
        raise InputError(
            "trace.meta has no 'robot' description: pass the robot (a dqlqr.Robot) explicitly"
        )
    return robot_from_spec(spec)


def _check_trace(robot: Any, trace: Any) -> tuple[Array, Array, Array, Array]:
    """``t, q, h, h_d`` of ``trace`` as float arrays, or an :class:`InputError` on shape."""
    arrays = []
    for name in ("t", "q", "h", "h_d"):
        if not hasattr(trace, name):
            raise InputError(f"trace: has no field {name!r} (expected a dqlqr Trace)")
        arrays.append(np.asarray(getattr(trace, name), dtype=np.float64))
    t, q, h, h_d = arrays
    if t.ndim != 1 or t.size == 0:
        raise InputError(f"trace.t: expected a non-empty vector of times, got shape {t.shape}")
    K = t.size
    expected = {"q": (K, robot.nq), "h": (K, 8), "h_d": (K, 8)}
    for name, arr in (("q", q), ("h", h), ("h_d", h_d)):
        if arr.shape != expected[name]:
            raise InputError(
                f"trace.{name}: expected shape {expected[name]} (K = {K} samples"
                + (f", nq = {robot.nq} for robot {robot.name!r}" if name == "q" else "")
                + f"), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InputError(f"trace.{name}: has NaN or infinite entries")
    return t, q, h, h_d


def _meshcat() -> Any:
    with warnings.catch_warnings():
        # meshcat 0.3.2 imports zmq.eventloop.ioloop, which pyzmq deprecates
        warnings.filterwarnings("ignore", message=".*zmq.eventloop.ioloop", category=Warning)
        import meshcat
        import meshcat.animation
        import meshcat.geometry
        import meshcat.visualizer
    return meshcat


# ------------------------------------------------------------------------------ server

# The meshcat server, run as ``python -c``: meshcat's own launcher cannot take a web port, and
# its stderr pipe is never drained. This one reports its URLs (or why it could not start) on
# stdout, then writes nowhere, and exits when its parent dies so no orphan outlives a crash.
_SERVER = r"""
import os, sys, warnings
warnings.simplefilter("ignore")
port = int(sys.argv[1]) if sys.argv[1] else None
parent = os.getppid()
host = sys.argv[2]
try:
    import tornado.web
    # meshcat binds its ZeroMQ socket to `host` but the web server to every interface
    listen = tornado.web.Application.listen
    def listen_on_host(self, port, address=None, **kwargs):
        return listen(self, port, address=host, **kwargs)
    tornado.web.Application.listen = listen_on_host
    from meshcat.servers.zmqserver import ZMQWebSocketBridge
    bridge = ZMQWebSocketBridge(host=host, port=port)
except OSError as exc:
    print(f"error={exc.errno}:{exc.strerror}", flush=True)
    sys.exit(3)
except Exception as exc:
    print(f"error=0:{type(exc).__name__}: {exc}", flush=True)
    sys.exit(4)
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
null = os.open(os.devnull, os.O_WRONLY)
os.dup2(null, 1)
os.dup2(null, 2)
import tornado.ioloop
def watch():
    if os.getppid() != parent:
        bridge.ioloop.stop()
tornado.ioloop.PeriodicCallback(watch, 1000).start()
try:
    bridge.run()
except KeyboardInterrupt:
    pass
"""


class LiveViewer:
    """A meshcat server on loopback (a child process) and a ``meshcat.Visualizer`` talking to it.

    ``port`` is the web port; ``None`` picks the first free one from 7000 up. A port already
    in use raises :class:`InputError`. ``host`` is the address both of the server's sockets
    (the web page and its ZeroMQ command socket) bind to: loopback (:data:`HOST`) unless asked;
    anyone who can reach another address can watch the scene and send it commands. Use it as
    a context manager (or :func:`viewer`)::

        with LiveViewer() as live:
            build_scene(live.vis, robot, trace)
            print(live.url)

    :meth:`close` (run on exit from the ``with`` block, and at interpreter exit) closes the
    connection and stops the server process: nothing is left running.
    """

    def __init__(self, *, port: int | None = None, timeout: float = 30.0, host: str = HOST) -> None:
        if port is not None and not (isinstance(port, int) and 0 < port < 65536):
            raise InputError(f"port: expected a TCP port number 1..65535, got {port!r}")
        self.host = check_host(host)
        self.requested_port = port
        self.timeout = float(timeout)
        self.vis: Any = None
        self.url = ""
        self.zmq_url = ""
        self._proc: subprocess.Popen[bytes] | None = None
        self._finalizer: weakref.finalize[Any, Any] | None = None

    @property
    def pid(self) -> int | None:
        """Process id of the meshcat server (``None`` before :meth:`start`)."""
        return self._proc.pid if self._proc is not None else None

    @property
    def port(self) -> int | None:
        """The web port the server listens on."""
        if not self.url:
            return None
        return int(self.url.split("://", 1)[1].split("/", 1)[0].rsplit(":", 1)[1])

    @property
    def alive(self) -> bool:
        """Whether the server process is running."""
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> LiveViewer:
        """Start the server, wait for its URLs and connect; returns ``self``."""
        if self._proc is not None:
            return self
        port = "" if self.requested_port is None else str(self.requested_port)
        proc = subprocess.Popen(
            [sys.executable, "-u", "-c", _SERVER, port, self.host],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,  # Ctrl-C goes to us; we stop the server in order
        )
        self._proc = proc
        self._finalizer = weakref.finalize(self, _stop, proc, None)
        try:
            found = _read_startup(proc, self.timeout)
            if "error" in found:
                code, _, reason = found["error"].partition(":")
                proc.wait(timeout=10)
                if self.requested_port is not None and int(code) == errno.EADDRINUSE:
                    raise InputError(
                        f"port {self.requested_port} on {self.host} is already in use: choose "
                        "another port, or none to pick a free one"
                    )
                raise RunError(f"the meshcat server could not start: {reason}")
            if "web_url" not in found:
                detail = _tail(proc)
                raise RunError(f"the meshcat server exited before it was ready{detail}")
            assert proc.stderr is not None
            proc.stderr.close()
            self.zmq_url, self.url = found["zmq_url"], found["web_url"]
            self.vis = _connect(self.zmq_url, self.url, proc)
            self._finalizer.detach()
            self._finalizer = weakref.finalize(self, _stop, proc, self.vis.window)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Disconnect and stop the server (waits for it to exit). Safe to call twice."""
        if self._finalizer is not None:
            self._finalizer()
        self.vis = None

    def __enter__(self) -> LiveViewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextlib.contextmanager
def viewer(
    *, port: int | None = None, timeout: float = 30.0, host: str = HOST
) -> Iterator[LiveViewer]:
    """A started :class:`LiveViewer`, stopped on exit: ``with viewer() as live: ...``."""
    live = LiveViewer(port=port, timeout=timeout, host=host).start()
    try:
        yield live
    finally:
        live.close()


def _read_startup(proc: subprocess.Popen[bytes], timeout: float) -> dict[str, str]:
    """The ``key=value`` lines the server prints before it serves (``web_url`` or ``error``)."""
    lines: queue.Queue[str | None] = queue.Queue()
    stdout = proc.stdout
    assert stdout is not None

    def pump() -> None:
        for raw in stdout:
            line = raw.decode("utf-8", "replace").strip()
            lines.put(line)
            if line.startswith(("web_url=", "error=")):
                break
        lines.put(None)

    threading.Thread(target=pump, name="meshcat-startup", daemon=True).start()
    found: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    while "web_url" not in found and "error" not in found:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            raise RunError(f"the meshcat server did not start within {timeout:g} s") from None
        if line is None:
            break
        key, sep, value = line.partition("=")
        if sep and key in ("zmq_url", "web_url", "error"):
            found[key] = value
    return found


def _tail(proc: subprocess.Popen[bytes]) -> str:
    try:
        _, err = proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        return ""
    text = (err or b"").decode("utf-8", "replace").strip().splitlines()
    return f": {text[-1]}" if text else f" (exit code {proc.returncode})"


def _connect(zmq_url: str, web_url: str, proc: subprocess.Popen[bytes]) -> Any:
    """A ``meshcat.Visualizer`` on the running server (meshcat's own constructor prints)."""
    mc = _meshcat()
    window = mc.visualizer.ViewerWindow.__new__(mc.visualizer.ViewerWindow)
    window.server_proc = proc
    window.zmq_url = zmq_url
    window.web_url = web_url
    window.connect_zmq()
    return mc.visualizer.Visualizer(window=window)


def _stop(proc: subprocess.Popen[bytes], window: Any) -> None:
    """Close the ZMQ socket and stop the server; meshcat 0.3.2's ``close()`` is broken."""
    if window is not None:
        window.zmq_socket.close(linger=0)
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for pipe in (proc.stdout, proc.stderr):
        if pipe is not None:
            pipe.close()


def check_host(host: str) -> str:
    """``host`` if it is an IPv4 address (meshcat's ZeroMQ URL takes no IPv6), else an error."""
    import ipaddress

    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        raise InputError(
            f"--host: expected an IPv4 address such as 127.0.0.1 (loopback, the default) or "
            f"0.0.0.0 (every interface), got {host!r}"
        ) from None
    return host


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (only this machine can connect)."""
    import ipaddress

    return ipaddress.ip_address(host).is_loopback


# ------------------------------------------------------------------------------ entry points


def serve(
    robot: Any,
    trace: Any,
    *,
    open_browser: bool = False,
    port: int | None = None,
    fps: float = DEFAULT_FPS,
    out: TextIO | None = None,
    host: str = HOST,
    measured: bool = False,
    hulls: bool = False,
) -> None:
    """Play ``trace`` in a meshcat server on loopback until Ctrl-C (or SIGTERM), then stop it.

    ``host`` binds the server to another address (``"0.0.0.0"``: every interface); anyone who
    can reach it can then watch the run and send the scene commands, so it is never the default.

    Prints the URL to ``out`` (default stdout; pass ``sys.stderr`` when stdout carries JSON),
    opens it in the default browser if ``open_browser``. ``robot`` may be ``None`` (loaded from
    ``trace.meta["robot"]``). ``measured``: play the measured joints, ``hulls``: draw the arm's
    collision hulls (:func:`build_scene`).
    Returns once the server has exited.
    """
    robot = _resolve_robot(robot, trace)
    _check_trace(robot, trace)
    stream = sys.stdout if out is None else out
    with _interrupt_on_term(), LiveViewer(port=port, host=host) as live:
        # Ctrl-C from here on is the normal way to stop, wherever it lands (a loaded machine
        # can deschedule this thread between printing the URL and the wait loop)
        try:
            build_scene(live.vis, robot, trace, fps=fps, measured=measured, hulls=hulls)
            print(f"meshcat: {live.url}  (Ctrl-C to stop)", file=stream, flush=True)
            if open_browser:
                webbrowser.open(live.url, new=2)
            while live.alive:
                time.sleep(0.2)
        except KeyboardInterrupt:
            return
        raise RunError("the meshcat server stopped unexpectedly")


@contextlib.contextmanager
def _interrupt_on_term() -> Iterator[None]:
    """Turn SIGTERM and SIGHUP into KeyboardInterrupt, so a killed ``serve`` still cleans up."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    names = ("SIGTERM", "SIGHUP")
    old = {n: signal.signal(getattr(signal, n), handler) for n in names if hasattr(signal, n)}
    try:
        yield
    finally:
        for n, h in old.items():
            signal.signal(getattr(signal, n), h)


def render_html(
    robot: Any,
    trace: Any,
    *,
    fps: float = DEFAULT_FPS,
    measured: bool = False,
    hulls: bool = False,
) -> str:
    """The scene of ``trace`` as one self-contained HTML page (meshcat's ``static_html``);
    ``hulls``: with the arm's collision hulls (:func:`build_scene`).

    Starts a meshcat server for the purpose and stops it before returning.
    """
    robot = _resolve_robot(robot, trace)
    _check_trace(robot, trace)
    with LiveViewer() as live:
        build_scene(live.vis, robot, trace, fps=fps, measured=measured, hulls=hulls)
        return str(live.vis.static_html())


def write_html(
    path: str | Path,
    robot: Any,
    trace: Any,
    *,
    fps: float = DEFAULT_FPS,
    measured: bool = False,
    hulls: bool = False,
) -> Path:
    """Write the animation of ``trace`` as one HTML file that plays offline; returns the path
    (``hulls``: with the arm's collision hulls, :func:`build_scene`).

    The file is written atomically (a temporary file in the same folder, then renamed). A
    missing output folder raises :class:`InputError`.
    """
    path = check_output_path(path, example="play.html")
    html = render_html(robot, trace, fps=fps, measured=measured, hulls=hulls)
    atomic_write_bytes(path, html.encode("utf-8"))
    return path
