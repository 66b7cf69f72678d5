"""A sweep's batches on Dask workers: a local cluster of processes, or a running scheduler.

Dask (``dask.distributed``, ``pip install "dqlqr[cluster]"``) is imported only here, and only
when a sweep asks for more than one worker or a scheduler. The client (this process) builds
every batch, so the workers need dqlqr, but not the scenario's files: a batch carries its
reference samples, weights and limits as data, and its robot as a *recipe* (a built-in's name,
or the URDF's text, read here). Each worker's dqlqr version is checked before any batch is
sent. Batches come back as they complete and are written by the client, in run order (see
:mod:`dqlqr.studies.sweep`), so the file is the in-process sweep's, bit for bit. A worker that
dies costs its batch: the scheduler runs it again on another.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dqlqr.studies.axes import SweepError

INSTALL_HINT = 'pip install "dqlqr[cluster]" (Dask\'s distributed scheduler)'

#: Dask settings of the local cluster: its bookkeeping off or slowed down. By default every
#: worker samples its running task's stack every 10 ms (the dashboard's profile, and there is
#: no dashboard here), and each of the scheduler, the client, the nannies and the workers wakes
#: its event loop every 20 ms (a health check), polls psutil every 500 ms (the system monitor)
#: and every 100 ms (the memory monitor): 0.14 of this machine's 2 cores on an idle cluster
#: of two workers, against 0.02 with these (``benchmarks/profile_cluster.py``). A
#: sweep's batches last seconds and need none of it. The workers' environment keeps Dask's one
#: BLAS/OpenMP thread but not its ``MALLOC_TRIM_THRESHOLD_=65536``: glibc then hands every
#: block above 128 kB back to the system and takes it again, zeroed, at the next step (a
#: million page faults per two batches of 64 runs instead of 16 000, 40-55 % more time per
#: batch on a worker than in the command's own process).
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.nanny.pre-spawn-environ": {
        "OMP_NUM_THREADS": 1,
        "MKL_NUM_THREADS": 1,
        "OPENBLAS_NUM_THREADS": 1,
    },
}


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise SweepError(
            f"more than one worker, or a scheduler, needs Dask: {INSTALL_HINT}; or run "
            "with --workers 1 (workers=1)"
        ) from None
    return distributed


def connect(
    address: str,
    *,
    ca_file: str | os.PathLike[str] | None = None,
    cert: str | os.PathLike[str] | None = None,
    key: str | os.PathLike[str] | None = None,
    timeout: float = 30.0,
) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` (``tcp://host:8786``, or
    ``tls://...`` with the CA file, this client's certificate and key: Dask's ``Security``)."""
    distributed = _distributed()
    security = None
    tls = {"tls_ca_file": ca_file, "tls_client_cert": cert, "tls_client_key": key}
    if address.startswith("tls://") and any(v is None for v in tls.values()):
        raise SweepError(
            f"--scheduler {address}: a tls:// scheduler needs --tls-ca-file, --tls-cert and "
            "--tls-key (the CA certificate, this client's certificate and key)"
        )
    if any(v is not None for v in tls.values()):
        for name, value in tls.items():
            if value is not None and not Path(value).is_file():
                raise SweepError(f"{value}: {name.replace('_', ' ')} file not found")
        security = distributed.Security(
            **{k: None if v is None else str(v) for k, v in tls.items()}, require_encryption=True
        )
    try:
        return distributed.Client(address, security=security, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--scheduler {address}: cannot connect ({exc})") from None


def robot_recipe(robot: Any) -> dict[str, Any]:
    """What a worker needs to load ``robot`` again: a built-in's name and frame, or the
    URDF's text, its tool frame and locked joints (meshes are not needed to simulate)."""
    if robot.builtin:
        return {"name": robot.name, "frame": robot.frame}
    text = Path(robot.urdf_path).read_bytes()
    return {
        "urdf": text,
        "name": robot.name,
        "frame": robot.frame,
        "locked_joints": list(robot.locked_joints),
    }


_ROBOTS: dict[str, Any] = {}


def robot_from_recipe(recipe: dict[str, Any]) -> Any:
    """The robot of :func:`robot_recipe`, loaded once per process."""
    from dqlqr.robot import load_robot

    digest = hashlib.sha256(repr(sorted(recipe.items())).encode()).hexdigest()
    if digest not in _ROBOTS:
        if "urdf" not in recipe:
            _ROBOTS[digest] = load_robot(recipe["name"], frame=recipe["frame"])
        else:
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / f"{recipe['name']}.urdf"
                path.write_bytes(recipe["urdf"])
                _ROBOTS[digest] = load_robot(
                    urdf=path, frame=recipe["frame"], locked_joints=recipe["locked_joints"]
                )
    return _ROBOTS[digest]


def portable(batch: Any) -> tuple[dict[str, Any], dict[str, Any], Any]:
    """``(recipe, scenario fields but the robot, the batch without its scenario)``: what a
    worker gets (plain data; the batch is a :class:`~dqlqr.studies.sweep.Batch`)."""
    scn = batch.scenario
    fields = {f.name: getattr(scn, f.name) for f in dataclasses.fields(scn) if f.init}
    del fields["robot"]
    return robot_recipe(scn.robot), fields, dataclasses.replace(batch, scenario=None)


def run_portable(recipe: dict[str, Any], fields: dict[str, Any], shell: Any) -> list[Any]:
    """:meth:`Batch.run <dqlqr.studies.sweep.Batch.run>` on a worker: the batch's scenario
    rebuilt around the robot of its recipe. (This module does not import the sweep's: the
    batch brings its class, and so its :func:`~dqlqr.studies.sweep.run_batch`, along.)"""
    from dqlqr.scenario import Scenario

    scenario = Scenario(robot=robot_from_recipe(recipe), **fields)
    return dataclasses.replace(shell, scenario=scenario).run()


def check_workers(client: Any, timeout: float = 60.0) -> None:
    """Raise :class:`SweepError` unless every worker has this dqlqr version."""
    from dqlqr.version import __version__

    def version() -> str | None:  # pickled by value: runs even where dqlqr is missing
        # the worker's dqlqr, whatever its version (its package's __version__, the contract
        # any dqlqr keeps): a question to the other process, not a dependency of this module
        # (so not an import statement, which tests/test_imports.py would count)
        import importlib

        try:
            return str(importlib.import_module("dqlqr").__version__)
        except ImportError:
            return None

    try:
        client.wait_for_workers(1, timeout=timeout)
    except TimeoutError:
        raise SweepError(f"the Dask cluster has no worker after {timeout:g} s") from None
    for worker, theirs in sorted(client.run(version).items()):
        if theirs != __version__:
            have = "no dqlqr" if theirs is None else f"dqlqr {theirs}"
            raise SweepError(
                f"Dask worker {worker} has {have}, this client dqlqr {__version__}; install "
                "the same dqlqr on every worker"
            )


def run_on_dask(
    batches: Sequence[Any],
    done: Callable[[list[Any]], None],
    *,
    workers: int = 2,
    client: Any = None,
) -> None:
    """Run ``batches`` on ``client``'s cluster, or on a local cluster of ``workers``
    processes started and closed here; call ``done(results)`` as each batch completes.

    A sweep of one batch runs in this process (a cluster would only cost its start-up).
    """
    if client is None and len(batches) <= 1:
        for batch in batches:
            done(batch.run())
        return
    distributed = _distributed()
    if client is not None:
        check_workers(client)
        _submit_all(distributed, client, batches, done)
        return
    with local_cluster(workers) as client:
        check_workers(client)
        _submit_all(distributed, client, batches, done)


@contextmanager
def local_cluster(workers: int) -> Iterator[Any]:
    """A ``distributed.Client`` of a ``LocalCluster`` of ``workers`` processes of one thread,
    no dashboard, :data:`QUIET_CLUSTER`; the cluster and its processes closed on leaving
    (also on an exception or Ctrl-C)."""
    import logging

    distributed = _distributed()  # first: without Dask, the message saying how to install it
    import dask

    cluster = client = None
    with dask.config.set(QUIET_CLUSTER):  # the workers are given the config they start with
        try:
            cluster = distributed.LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # the scheduler's HTTP server (health, metrics) on a free loopback port, not on
                # 8787, which another cluster may hold (a warning on stderr then)
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                # a worker's heartbeat racing the scheduler's shutdown logs an ERROR; what
                # matters (a batch's error, a lost worker) reaches the client through Dask
                silence_logs=logging.CRITICAL,
            )
            client = distributed.Client(cluster)
            yield client
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()


def _submit_all(
    distributed: Any,
    client: Any,
    batches: Sequence[Any],
    done: Callable[[list[Any]], None],
) -> None:
    futures = [client.submit(run_portable, *portable(batch), pure=False) for batch in batches]
    try:
        for future in distributed.as_completed(futures):
            done(future.result())
    finally:
        client.cancel(futures)
