"""dyngen batch: TASKS.csv in, one P0 record per task out, equal to single optimize runs."""
from __future__ import annotations

import csv
import dataclasses
import json

import pytest

from dyngen.campaign import CampaignError, run_search
from dyngen.model import ActuatorBounds, Task
from dyngen.report import order_json
from dyngen.synthesize import SynthesisConfig
from dyngen.tasks import read_tasks, run_batch

FAST = SynthesisConfig(scan_points=11)
TASKS = """start,target,upper,lower
0 0,2 1,,
0 0,1.5 0.5,,
0.5 0.2,-0.5 0.8,,
0 0,2 1,700 450,-650 -450
"""


@pytest.fixture
def tasks_file(tmp_path):
    path = tmp_path / "tasks.csv"
    path.write_text(TASKS)
    return path




def single_optimize(compiled, start, target, upper=None, lower=None):
    model = compiled.model
    bounds = ActuatorBounds(upper=tuple(upper or model.bounds.upper), lower=tuple(lower or model.bounds.lower))
    task = Task(start=tuple(start), target=tuple(target), tolerance=model.task.tolerance)
    one = dataclasses.replace(compiled, model=dataclasses.replace(model, task=task, bounds=bounds))
    return run_search(one, FAST)


def without_seconds(record):
    return {k: v for k, v in record.items() if k not in ("seconds", "search_seconds", "task")}


def test_batch_records_equal_single_optimize_runs(compiled_models, tasks_file):
    compiled = compiled_models("polar")
    tasks = read_tasks(tasks_file, compiled.model)
    assert [t.row for t in tasks] == [1, 2, 3, 4] and tasks[3].upper == (700.0, 450.0)
    records = run_batch(compiled, tasks, FAST)
    for task, record in zip(tasks, records):
        single = single_optimize(compiled, task.start, task.target, task.upper, task.lower)
        expected = json.loads(json.dumps(order_json(single.best), default=lambda a: a.tolist()))
        assert without_seconds(record) == {**{k: v for k, v in expected.items() if k != "seconds"},
                                           "search_status": "optimal"}
        assert record["task"]["start"] == list(task.start) and record["task"]["row"] == task.row
    assert abs(records[0]["T"] - 2.1146959) < 1e-6  # the paper's task
    assert records[3]["task"]["upper"] == [700.0, 450.0] and records[3]["T"] < records[0]["T"]
    parallel = run_batch(compiled, tasks, dataclasses.replace(FAST, workers=2))
    assert [without_seconds(r) for r in parallel] == [without_seconds(r) for r in records]


def test_cli_batch_writes_csv_and_json_lines(cli, tasks_file, tmp_path):
    jsonl, table = tmp_path / "out.jsonl", tmp_path / "out.csv"
    proc = cli("batch", "polar", tasks_file, "--output", jsonl, "--scan-points", "11")
    assert proc.returncode == 0, proc.stderr
    records = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert len(records) == 4
    assert set(records[0]) >= {"task", "order", "start", "switch", "final", "T", "status"}
    proc = cli("batch", "polar", tasks_file, "--output", table, "--scan-points", "11", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(table.read_text().splitlines()))
    assert [float(r["T"]) for r in rows] == pytest.approx([r["T"] for r in records], rel=1e-11)
    assert rows[0]["order"] == "1 2" and rows[3]["task_upper"] == "700 450"
    proc = cli("batch", "polar", tasks_file, "--json", "--scan-points", "11")
    doc = json.loads(proc.stdout)
    assert [r["T"] for r in doc["tasks"]] == [r["T"] for r in records]


@pytest.mark.parametrize("text, message", [
    ("start,target\n0 0,2\n", "row 1, column target: expected 2 finite numbers"),
    ("start,target\n0 0,2 x\n", "row 1, column target"),
    ("start,goal\n0 0,2 1\n", "missing target"),
    ("start,target\n", "no tasks"),
    ("start,target,upper,lower\n0 0,2 1,500 500,600 -500\n", "row 1"),
])
def test_bad_task_files_are_one_line_errors(cli, tmp_path, text, message):
    path = tmp_path / "tasks.csv"
    path.write_text(text)
    proc = cli("batch", "polar", path)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_unknown_output_extension_is_refused_before_work(cli, tasks_file, tmp_path):
    proc = cli("batch", "polar", tasks_file, "--output", tmp_path / "out.xlsx")
    assert proc.returncode == 2 and "unknown extension" in proc.stderr


def test_infeasible_static_task_record(compiled_models, tmp_path):
    """planar2r with a shoulder bound below the 156.96 N m its target needs (g (m1 l1/2 + m2 l1))."""
    compiled = compiled_models("planar2r")
    path = tmp_path / "tasks.csv"
    path.write_text("start,target,upper,lower\n-1.5707963267948966 0,0 1.5707963267948966,156 150,-156 -150\n")
    (record,) = run_batch(compiled, read_tasks(path, compiled.model), FAST)
    assert record["status"] == "infeasible_static" and record["T"] is None and record["order"] is None
    assert record["joint"] == 1 and record["needed"] == pytest.approx(9.81 * 16.0, rel=1e-9)
    assert record["bound"] == 156.0


def test_read_tasks_rejects_a_task_outside_the_limits(compiled_models, tmp_path):
    path = tmp_path / "tasks.csv"
    path.write_text("start,target\n0 0 0,2 1 5\n")
    with pytest.raises(CampaignError, match="row 1"):
        read_tasks(path, compiled_models("cylindrical").model)


def test_unwritable_output_is_refused_before_work(cli, tasks_file, tmp_path):
    proc = cli("batch", "polar", tasks_file, "--output", tmp_path / "missing" / "out.csv")
    assert proc.returncode == 2 and "cannot write" in proc.stderr and proc.stdout == ""


def test_output_onto_the_task_file_is_refused(cli, tasks_file):
    proc = cli("batch", "polar", tasks_file, "--output", tasks_file.with_suffix(".csv"))
    assert proc.returncode == 2 and "is an input" in proc.stderr
    assert tasks_file.read_text() == TASKS
