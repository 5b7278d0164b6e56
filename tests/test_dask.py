"""Dask: a LocalCluster, and ``dask scheduler`` + ``dask worker`` processes on 127.0.0.1,
give the serial results (orders and batches)."""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import distributed  # the [test] extra includes dask[distributed]
import pytest

from dyngen.campaign import CampaignConfig, run_search
from dyngen.report import order_json
from dyngen.synthesize import SynthesisConfig
from dyngen.tasks import read_tasks, run_batch

ROOT = Path(__file__).resolve().parents[1]
FAST = SynthesisConfig(scan_points=11)


def comparable(orders):
    return json.loads(json.dumps([{k: v for k, v in order_json(o).items() if k != "seconds"} for o in orders],
                                 default=lambda a: a.tolist()))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_local_cluster_gives_the_serial_result(compiled_models):
    compiled = compiled_models("cylindrical")
    serial = run_search(compiled, FAST)
    on_dask = run_search(compiled, dataclasses.replace(FAST, workers=2), CampaignConfig(dask="local"))
    assert on_dask.status == "optimal" and on_dask.orders_done == 6
    assert comparable(on_dask.orders) == comparable(serial.orders)
    assert comparable([on_dask.best]) == comparable([serial.best])


@pytest.fixture(scope="module")
def dask_processes(isolated_cache, tmp_path_factory):
    """A ``dask scheduler`` and a ``dask worker`` on 127.0.0.1 (free ports), killed at the end."""
    exe = shutil.which("dask")
    if exe is None:
        pytest.fail("the `dask` command (dask[distributed]) is not on PATH")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               DYNGEN_CACHE_DIR=str(isolated_cache))
    logs = tmp_path_factory.mktemp("dask-logs")
    started = []
    try:
        started.append(subprocess.Popen(
            [exe, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            env=env, stdout=open(logs / "scheduler.log", "w"), stderr=subprocess.STDOUT))
        started.append(subprocess.Popen(
            [exe, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard",
             "--host", "127.0.0.1", "--local-directory", str(logs)],
            env=env, stdout=open(logs / "worker.log", "w"), stderr=subprocess.STDOUT))
        client = distributed.Client(address, timeout=60)
        client.wait_for_workers(2, timeout=120)
        client.close()
        yield address
    finally:
        for proc in reversed(started):
            proc.terminate()
        for proc in reversed(started):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)


def test_dask_worker_processes_give_the_serial_result(compiled_models, dask_processes):
    compiled = compiled_models("polar")
    serial = run_search(compiled, FAST)
    remote = run_search(compiled, FAST, CampaignConfig(dask=dask_processes))
    assert comparable(remote.orders) == comparable(serial.orders) and remote.status == "optimal"


def test_batch_on_dask_worker_processes_equals_serial(compiled_models, dask_processes, tmp_path):
    compiled = compiled_models("polar")
    path = tmp_path / "tasks.csv"
    path.write_text("start,target\n0 0,2 1\n0 0,1.5 0.5\n0.5 0.2,-0.5 0.8\n0 0,0.5 1\n")
    tasks = read_tasks(path, compiled.model)
    strip = lambda records: [{k: v for k, v in r.items() if k not in ("seconds", "search_seconds")}  # noqa: E731
                             for r in records]
    serial = run_batch(compiled, tasks, FAST)
    remote = run_batch(compiled, tasks, FAST, dask=dask_processes)
    assert strip(remote) == strip(serial)
    assert all(r["T"] is not None for r in remote)


def test_cli_optimize_on_dask(dask_processes, capsys):
    from dyngen.cli import main

    assert main(["optimize", "polar", "--json", "--scan-points", "11"]) == 0
    serial = json.loads(capsys.readouterr().out)
    assert main(["optimize", "polar", "--json", "--scan-points", "11", "--dask", dask_processes]) == 0
    remote = json.loads(capsys.readouterr().out)
    drop = lambda o: {k: v for k, v in o.items() if k != "seconds"}  # noqa: E731
    assert [drop(o) for o in remote["orders"]] == [drop(o) for o in serial["orders"]]


def test_unreachable_scheduler_is_a_one_line_error(capsys, monkeypatch):
    from dyngen import distributed as dd
    from dyngen.cli import main

    monkeypatch.setattr(dd, "CONNECT_TIMEOUT", 2.0)
    code = main(["optimize", "polar", "--dask", f"tcp://127.0.0.1:{free_port()}"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot reach the Dask scheduler" in err and len(err.strip().splitlines()) == 1
