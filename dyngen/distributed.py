"""Worker processes and Dask: where chunks of orders (or of tasks) run.

Each worker keeps, per process and thread, one compiled model per model spec and one
:class:`~dyngen.simulate.Simulator` per integrator setting, so a model is loaded once per
worker, not once per order. A forked worker process reuses its parent's compiled model; any
other worker (a spawned process, a Dask worker) loads it with
:func:`dyngen.build.build_model`, which finds the library in its cache (or builds it
there). What travels is the picklable :class:`~dyngen.model.ManipulatorModel` and the
configs; ctypes handles never do.

Chunks are sized from the measured time per item to take about
:data:`dyngen.campaign.CHUNK_SECONDS` each (one item per worker first), at most
:data:`dyngen.campaign.MAX_CHUNK`, and no more than a fair share of what is left.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
import os
import signal
import threading
from typing import Callable, Iterator

from .errors import DyngenError

CONNECT_TIMEOUT = 10.0  # s to reach a Dask scheduler
_PARENT: dict = {}  # model key -> CompiledModel of the parent, inherited by forked workers
_LOCAL = threading.local()


class DistributedError(DyngenError, ValueError):
    """Dask is missing or its scheduler cannot be reached."""


def model_key(model) -> str:
    return hashlib.sha256(repr(model).encode()).hexdigest()[:20]


def worker_compiled(model):
    """This worker's compiled model for ``model`` (loaded once per process and thread)."""
    cache = getattr(_LOCAL, "compiled", None)
    if cache is None:
        cache = _LOCAL.compiled = {}
    key = model_key(model)
    if key not in cache:
        compiled = _PARENT.get(key)
        if compiled is None:
            from .build import build_model

            compiled = build_model(model)
        cache[key] = (compiled, {})
    return cache[key]


def worker_simulator(model, simulate_config):
    compiled, sims = worker_compiled(model)
    if simulate_config not in sims:
        from .simulate import Simulator

        sims[simulate_config] = Simulator(compiled, simulate_config)
    return compiled, sims[simulate_config]


def search_chunk(model, config, chunk):
    """Search a chunk of orders [(index, order)] -> [(index, OrderResult)] on a worker."""
    from .synthesize import optimize_order

    compiled, sim = worker_simulator(model, config.shoot.simulate)
    return [(index, optimize_order(compiled, order, config, sim)) for index, order in chunk]


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us


class _ChunkSizer:
    def __init__(self, workers: int, remaining: int, fixed: int | None):
        from .campaign import CHUNK_SECONDS, MAX_CHUNK

        self.workers, self.left, self.fixed = max(workers, 1), remaining, fixed
        self.target, self.cap = CHUNK_SECONDS, MAX_CHUNK
        self.seconds, self.count = 0.0, 0

    def observe(self, seconds: float) -> None:
        self.seconds += seconds
        self.count += 1

    def next(self) -> int:
        if self.fixed is not None:
            size = self.fixed
        elif self.count == 0:
            size = 1
        else:
            per_item = max(self.seconds / self.count, 1e-6)
            size = max(1, min(self.cap, round(self.target / per_item)))
            size = min(size, max(1, math.ceil(self.left / (2 * self.workers))))
        size = max(0, min(size, self.left))
        self.left -= size
        return size


def _chunked_run(submit: Callable, wait_any: Callable, items: Iterator, sizer: _ChunkSizer,
                 inflight_max: int, seconds_of: Callable) -> Iterator[list]:
    """Keep up to ``inflight_max`` chunks running; yield each chunk's results as it ends."""
    inflight = set()

    def refill():
        while len(inflight) < inflight_max:
            chunk = list(itertools.islice(items, sizer.next()))
            if not chunk:
                return
            inflight.add(submit(chunk))

    refill()
    while inflight:
        for future in wait_any(inflight):
            inflight.discard(future)
            results = future.result()
            for item in results:
                sizer.observe(seconds_of(item))
            refill()
            yield results


def pool_chunks(compiled, workers: int, function, args: tuple, items, remaining: int, chunk: int | None,
                seconds_of: Callable) -> Iterator[list]:
    """Run ``function(model, *args, chunk)`` over chunks of ``items`` in ``workers`` local
    processes (forked where available, reusing ``compiled``)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    key = model_key(compiled.model)
    _PARENT[key] = compiled
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_ignore_sigint)
    sizer = _ChunkSizer(workers, remaining, chunk)
    finished = False
    try:
        yield from _chunked_run(lambda part: pool.submit(function, compiled.model, *args, part),
                                lambda fs: wait(fs, return_when=FIRST_COMPLETED)[0], items, sizer,
                                2 * workers, seconds_of)
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # stopped early (time limit, Ctrl-C, an error): do not wait for running chunks
            stop_pool(pool)
        _PARENT.pop(key, None)


def pool_runner(compiled, config, campaign, pending, remaining) -> Iterator[list]:
    """Orders in ``config.workers`` local processes."""
    return pool_chunks(compiled, config.workers, search_chunk, (config,), pending, remaining, campaign.chunk,
                       lambda item: item[1].seconds)


def stop_pool(pool) -> None:
    """Shut a process pool down at once; workers still running a chunk are terminated."""
    pool.shutdown(wait=False, cancel_futures=True)
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.join(5)


# -------------------------------------------------------------------------------- Dask

def connect(address: str, workers: int = 1):
    """A dask.distributed Client: ``"local"`` starts a LocalCluster of ``workers`` processes
    (all cores when ``workers`` is 1), anything else is a scheduler address. Returns
    (client, cluster or None)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise DistributedError("--dask needs dask.distributed, which is not installed: "
                               "pip install 'dyngen[dask]'") from None
    import logging

    for name in ("distributed", "tornado", "bokeh"):  # the scheduler's chatter is not our output
        logging.getLogger(name).setLevel(logging.CRITICAL)
    if address == "local":
        n = workers if workers > 1 else (os.cpu_count() or 1)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               scheduler_kwargs={"dashboard": False}, silence_logs=logging.CRITICAL)
        return Client(cluster), cluster
    try:
        return Client(address, timeout=CONNECT_TIMEOUT), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise DistributedError(f"--dask {address}: cannot reach the Dask scheduler ({exc})") from None


def dask_chunks(address: str, workers: int, function, model, args: tuple, items, remaining: int,
                chunk: int | None, seconds_of: Callable) -> Iterator[list]:
    """Run ``function(model, *args, chunk)`` over chunks of ``items`` on Dask."""
    from distributed import as_completed

    client, cluster = connect(address, workers)
    futures = []
    try:
        n_workers = max(len(client.scheduler_info().get("workers", {})), 1)
        model_future = client.scatter(model, broadcast=True)
        done = as_completed()

        def submit(part):
            future = client.submit(function, model_future, *args, part, pure=False)
            futures.append(future)
            done.add(future)
            return future

        def wait_any(inflight):
            return [next(done)]

        sizer = _ChunkSizer(n_workers, remaining, chunk)
        yield from _chunked_run(submit, wait_any, items, sizer, 2 * n_workers, seconds_of)
    finally:
        unfinished = [f for f in futures if not f.done()]
        if unfinished:
            client.cancel(unfinished)
        client.close()
        if cluster is not None:
            cluster.close()


def dask_runner(compiled, config, campaign, pending, remaining) -> Iterator[list]:
    """Orders on a Dask cluster (``campaign.dask``: an address or ``"local"``)."""
    serial_config = dataclasses.replace(config, workers=1)
    return dask_chunks(campaign.dask, config.workers, search_chunk, compiled.model, (serial_config,),
                       pending, remaining, campaign.chunk, lambda item: item[1].seconds)
