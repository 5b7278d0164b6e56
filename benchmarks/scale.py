"""The scale goals of the P0 search, measured in one run (``python -m benchmarks.scale``).

- ``puma``: the PUMA 560 with all six joints moving (0.3 to 0.5 rad): all 720 orders, with
  1 and 2 worker processes (wall time, T of the best order);
- ``batch``: K polar tasks with seeded random targets in the workspace (q1 in [0.3, 2] rad,
  q2 in [0.2, 1] m), serially and with 2 workers (wall time per task);
- ``dask``: the same batch on a Dask LocalCluster with 1 and with 2 workers.

Prints one line per measurement and the ratios. Times are wall times on this machine; run
it on an otherwise idle machine.
"""
from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

PUMA_TARGET = (0.5, -0.4, 0.3, 0.4, -0.3, 0.45)  # rad, from q^0 = 0


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def puma(workers_list=(1, 2)) -> None:
    from dyngen.build import build_model
    from dyngen.model import Task
    from dyngen.models import get_model
    from dyngen.synthesize import SynthesisConfig, synthesize

    base = get_model("puma560")
    model = dataclasses.replace(base, task=Task(start=(0.0,) * 6, target=PUMA_TARGET, tolerance=(0.01,) * 6))
    compiled = build_model(model)
    times = {}
    for workers in workers_list:
        res, seconds = _timed(lambda: synthesize(compiled, config=SynthesisConfig(workers=workers)))
        times[workers] = seconds
        best = res.best
        print(f"puma560, 6 joints moving: {res.orders_done}/{res.orders_total} orders, {workers} worker(s): "
              f"{seconds:.1f} s, {res.simulations} simulations, best order "
              f"{tuple(k + 1 for k in best.order) if best else None}, T = {best.T if best else float('nan'):.10f} s")
    if 1 in times and 2 in times:
        print(f"puma560: 2 workers / 1 worker speed-up {times[1] / times[2]:.2f}x")


def polar_tasks(count: int, seed: int = 42):
    from dyngen.tasks import BatchTask

    rng = np.random.default_rng(seed)
    return [BatchTask(row=i, start=(0.0, 0.0), target=(float(rng.uniform(0.3, 2.0)), float(rng.uniform(0.2, 1.0))))
            for i in range(count)]


def batch(count: int, dask: bool) -> None:
    from dyngen.build import build_model
    from dyngen.models import get_model
    from dyngen.synthesize import SynthesisConfig
    from dyngen.tasks import run_batch

    compiled = build_model(get_model("polar"))
    tasks = polar_tasks(count)
    runs = [("serial", 1, None), ("2 workers", 2, None)]
    if dask:
        runs = [("dask LocalCluster, 1 worker", 1, "local"), ("dask LocalCluster, 2 workers", 2, "local")]
    times = []
    for label, workers, address in runs:
        cluster = None
        if address == "local":  # a cluster of exactly `workers` processes, started outside the timing
            import logging

            from distributed import LocalCluster

            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   scheduler_kwargs={"dashboard": False}, silence_logs=logging.CRITICAL)
            address = cluster.scheduler_address
            run_batch(compiled, tasks[:4], SynthesisConfig(workers=workers), dask=address)  # workers load the model
        records, seconds = _timed(lambda: run_batch(compiled, tasks, SynthesisConfig(workers=workers), dask=address))
        if cluster is not None:
            cluster.close()
        ok = sum(r.get("search_status") == "optimal" for r in records)
        times.append(seconds)
        print(f"polar batch of {count} tasks, {label}: {seconds:.2f} s ({1e3 * seconds / count:.1f} ms per task), "
              f"{ok} optimal")
    print(f"polar batch: speed-up {times[0] / times[1]:.2f}x ({runs[1][0]} against {runs[0][0]})")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.scale", description=__doc__.splitlines()[0])
    p.add_argument("what", nargs="*", default=["puma", "batch", "dask"], choices=["puma", "batch", "dask"])
    p.add_argument("--tasks", type=int, default=1000, help="tasks of the polar batch (default 1000)")
    args = p.parse_args(argv)
    if "puma" in args.what:
        puma()
    if "batch" in args.what:
        batch(args.tasks, dask=False)
    if "dask" in args.what:
        batch(args.tasks, dask=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
