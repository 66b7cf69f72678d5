"""Where a 2-worker sweep's time goes: start-up, the batches on each worker, the tail, the client.

Run: ``python benchmarks/profile_cluster.py [--points 512] [--batch-size 64] [--workers 2]
[--stock]``

The sweep of ``benchmarks/bench_cluster.py`` (``paper``, ``time.step = 0.001``, ``weights.r =
log:1e-4:1:<points>``) through the library's own path (:func:`dqlqr.studies.cluster.local_cluster`
and :func:`~dqlqr.studies.cluster.run_on_dask`), timed phase by phase in this process, each
batch's compute interval on its worker from Dask's task stream, and the CPU of the client
process (the scheduler and the nannies live in it too) and of each worker, in and out of the
batches. ``--stock`` runs the same on a ``LocalCluster`` with Dask's default settings (not
:data:`~dqlqr.studies.cluster.QUIET_CLUSTER`) for comparison. ``--idle S`` also measures the
CPU an idle cluster burns in ``S`` seconds. BLAS on one thread. The other users of the machine
are reported as the CPU the machine spent beyond ours (``/proc/stat``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import time
from collections.abc import Iterator
from typing import Any

from bench_cluster import MachineCpu
from bench_sweep import ONE_THREAD


def own_cpu() -> float:
    """This process's CPU seconds (user + system), all threads."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


@contextlib.contextmanager
def stock_cluster(workers: int) -> Iterator[Any]:
    """The cluster of :func:`~dqlqr.studies.cluster.local_cluster` with Dask's defaults."""
    import logging

    import distributed

    with (
        distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=512)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--stock", action="store_true", help="Dask's default settings")
    parser.add_argument("--idle", type=float, default=0.0, help="seconds of an idle cluster")
    args = parser.parse_args()
    os.environ.update(ONE_THREAD)  # the workers inherit it

    marks: dict[str, float] = {}
    machine = MachineCpu()
    t0 = time.perf_counter()
    from dqlqr.studies.axes import axes_from
    from dqlqr.studies.cluster import check_workers, local_cluster, run_on_dask
    from dqlqr.studies.sweep import build_study

    over = {"time.step": [0.001], "weights.r": f"log:1e-4:1:{args.points}"}
    study = build_study("paper", axes_from(over))
    batches = study.batches(args.batch_size)
    marks["dqlqr imported, study and batches built"] = time.perf_counter() - t0
    t = time.perf_counter()
    import dask
    import distributed

    marks["distributed imported"] = time.perf_counter() - t
    t = time.perf_counter()
    cluster = stock_cluster if args.stock else local_cluster
    with cluster(args.workers) as client:
        client.wait_for_workers(args.workers)
        marks["cluster started (workers connected)"] = time.perf_counter() - t
        t = time.perf_counter()
        check_workers(client)
        marks["workers checked (they import dqlqr)"] = time.perf_counter() - t
        profiling = client.run(lambda: dask.config.get("distributed.worker.profile.enabled"))
        if args.idle > 0:
            c0, w0 = own_cpu(), client.run(own_cpu)
            time.sleep(args.idle)
            c1, w1 = own_cpu(), client.run(own_cpu)
            idle = (c1 - c0 + sum(w1[w] - w0[w] for w in w0)) / args.idle
            t0 += args.idle  # not part of the sweep
        client_cpu, workers_cpu = own_cpu(), client.run(own_cpu)
        arrivals: list[float] = []
        t = time.perf_counter()
        wall0 = time.time()
        with distributed.get_task_stream(client=client) as stream:
            run_on_dask(batches, lambda _: arrivals.append(time.perf_counter() - t), client=client)
        run = time.perf_counter() - t
        client_cpu = own_cpu() - client_cpu
        workers_cpu = {w: c - workers_cpu[w] for w, c in client.run(own_cpu).items()}
        marks[f"{len(batches)} batches of {args.batch_size} run"] = run
        t = time.perf_counter()
    marks["cluster closed"] = time.perf_counter() - t
    total = time.perf_counter() - t0
    others, steal = machine.others(own_cpu() + sum(workers_cpu.values()))

    tasks: dict[str, list[tuple[float, float]]] = {}
    for rec in stream.data:
        (compute,) = [s for s in rec["startstops"] if s["action"] == "compute"]
        tasks.setdefault(rec["worker"], []).append(
            (compute["start"] - wall0, compute["stop"] - wall0)
        )
    print(f"{'stock Dask settings' if args.stock else 'QUIET_CLUSTER'}; profiling: {profiling}")
    print(f"{args.points} LQR runs of 3000 steps on {args.workers} workers, BLAS 1 thread")
    for name, seconds in marks.items():
        print(f"  {name:55s} {seconds:8.2f} s")
    print(f"  {'whole':55s} {total:8.2f} s")
    busy_all = 0.0
    for worker, spans in sorted(tasks.items()):
        spans.sort()
        busy = sum(b - a for a, b in spans)
        busy_all += busy
        gaps = [spans[i + 1][0] - spans[i][1] for i in range(len(spans) - 1)]
        print(
            f"  worker {worker}: {len(spans)} batches, busy {busy:.2f} s "
            f"(CPU {workers_cpu[worker]:.2f} s), first starts at {spans[0][0]:.2f} s, "
            f"gaps between batches {sum(gaps):.2f} s (max {max(gaps, default=0):.3f}), "
            f"idle at the end {run - spans[-1][1]:.2f} s"
        )
    durations = sorted(b - a for spans in tasks.values() for a, b in spans)
    print(
        f"  a batch: {durations[0]:.2f} .. {durations[-1]:.2f} s, median "
        f"{durations[len(durations) // 2]:.2f} s; last result at {arrivals[-1]:.2f} s"
    )
    print(
        f"  client process (client, scheduler, nannies): {client_cpu:.2f} s CPU during the run "
        f"({client_cpu / run:.1%} of one core)"
    )
    if args.idle > 0:
        print(f"  an idle cluster: {idle:.3f} cores busy")
    print(f"  others on this machine meanwhile: {others / total:.2f} cores, steal {steal:.2f} s")
    fixed = total - run
    ideal = busy_all / args.workers
    print(
        f"  fixed (imports, study, start-up, check, close): {fixed:.2f} s; the batches' work "
        f"{busy_all:.2f} s / {args.workers} = {ideal:.2f} s; run beyond that (dispatch, tail): "
        f"{run - ideal:.2f} s"
    )


if __name__ == "__main__":
    main()
