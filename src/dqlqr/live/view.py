"""``--view`` of a live run: the arm in meshcat, drawn by another process at a low rate.

The loop only copies ``q`` into shared memory each cycle (:meth:`LiveView.update`, a few
microseconds, no lock); a child process (its own interpreter, so it never holds the loop's
GIL) draws the latest ``q`` ten times a second in a meshcat server on ``host``.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import RunError

Array = NDArray[np.float64]

#: Frames a second the viewer draws.
VIEW_RATE = 10.0


class LiveView:
    """The viewer process of a live run (module docstring)."""

    def __init__(self, robot: Any, *, host: str = "127.0.0.1", timeout: float = 60.0) -> None:
        self.spec = robot.spec()
        self.nq = robot.nq
        self.host, self.timeout = host, timeout
        ctx = mp.get_context("spawn")
        self._ctx = ctx
        self._shared = ctx.RawArray("d", self.nq)
        self._q = np.frombuffer(self._shared, dtype=np.float64)
        self._stop = ctx.RawValue("b", 0)
        self._proc: Any = None

    def start(self, out: TextIO) -> LiveView:
        """Start the process, wait for the meshcat URL and print it to ``out``."""
        parent, child = self._ctx.Pipe(duplex=False)
        self._proc = self._ctx.Process(
            target=_serve,
            args=(self.spec, self._shared, self._stop, child, self.host),
            daemon=True,
        )
        self._proc.start()
        if not parent.poll(self.timeout):
            self.close()
            raise RunError(f"--view: the viewer did not start within {self.timeout:g} s")
        message = parent.recv()
        if message.startswith("error:"):
            self.close()
            raise RunError(f"--view: {message[6:].strip()}")
        print(f"meshcat: {message}  (the live run's arm, {VIEW_RATE:g} frames a second)", file=out)
        return self

    def update(self, i: int, t: float, q: Array) -> None:
        """The loop's per-cycle hook: the latest ``q`` into shared memory."""
        self._q[:] = q

    def close(self) -> None:
        """Stop the viewer process (waits a little, then terminates it)."""
        if self._proc is None:
            return
        self._stop.value = 1
        self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=5)
        self._proc = None


def _serve(spec: dict[str, Any], shared: Any, stop: Any, conn: Any, host: str) -> None:
    """The child: a meshcat server, the robot drawn at ``q`` from ``shared`` until ``stop``."""
    try:
        import pinocchio as pin

        from dqlqr.robot import robot_from_spec
        from dqlqr.viz.playback import LiveViewer

        robot = robot_from_spec(spec)
        q = np.frombuffer(shared, dtype=np.float64)
        live = LiveViewer(host=host).start()
    except Exception as exc:  # reported to the parent, which stops the run before it starts
        conn.send(f"error: {type(exc).__name__}: {exc}")
        return
    try:
        model, data = robot.model, robot.model.createData()
        vm = robot.visual_model
        viz = None
        if vm is not None and int(vm.ngeoms) > 0:
            from pinocchio.visualize import MeshcatVisualizer

            viz = MeshcatVisualizer(model, None, vm)
            viz.initViewer(viewer=live.vis)
            viz.loadViewerModel()
        else:
            import meshcat.geometry as g

            for j in range(1, model.njoints):
                live.vis[f"frames/{model.names[j]}"].set_object(g.triad(0.15))
        conn.send(live.url)
        while not stop.value:
            now = np.array(q)
            if viz is not None:
                viz.display(now)
            else:
                pin.forwardKinematics(model, data, now)
                for j in range(1, model.njoints):
                    live.vis[f"frames/{model.names[j]}"].set_transform(data.oMi[j].homogeneous)
            time.sleep(1.0 / VIEW_RATE)
    finally:
        live.close()
