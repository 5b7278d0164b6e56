"""The P0 search at scale: order counts and the refusal, the static feasibility check against
closed forms, streaming, time limit, Ctrl-C and resume, and the progress bar beside --json."""
from __future__ import annotations

import dataclasses
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dyngen.build import build_model
from dyngen.campaign import (CampaignConfig, CampaignError, check_order_count, count_orders, iter_orders,
                             run_search)
from dyngen.feasibility import static_check
from dyngen.model import ActuatorBounds, make_model
from dyngen.models import get_model
from dyngen.report import order_json
from dyngen.synthesize import SynthesisConfig, synthesize

ROOT = Path(__file__).resolve().parents[1]
G = 9.81
FAST = SynthesisConfig(scan_points=11)




def comparable(orders):
    """Order records without their wall-clock time."""
    return [{k: v for k, v in order_json(o).items() if k != "seconds"} for o in orders]


def same_json(a, b):
    return json.dumps(a, sort_keys=True, default=lambda x: np.asarray(x).tolist()) == \
        json.dumps(b, sort_keys=True, default=lambda x: np.asarray(x).tolist())


# ------------------------------------------------------------------------- order counts

def test_orders_are_counted_and_generated_lazily():
    model = get_model("planar12")
    assert count_orders(model, SynthesisConfig()) == math.factorial(12)
    orders = iter_orders(model, SynthesisConfig())
    assert not isinstance(orders, (list, tuple))
    assert next(orders) == tuple(range(12))
    with pytest.raises(CampaignError, match="479,001,600 orders"):
        check_order_count(model, SynthesisConfig())
    assert check_order_count(model, SynthesisConfig(), max_orders=math.factorial(12)) == math.factorial(12)


def test_cli_refuses_a_search_above_the_limit_in_one_line(cli):
    proc = cli("optimize", "planar12")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "479,001,600 orders" in lines[0] and "--max-orders" in lines[0]
    assert proc.stdout == ""


def test_max_orders_raises_and_lowers_the_limit(cli):
    refused = cli("optimize", "polar", "--max-orders", "1")
    assert refused.returncode == 2 and "2 orders" in refused.stderr
    ok = cli("optimize", "polar", "--max-orders", "2", "--json", "--scan-points", "11")
    assert ok.returncode == 0, ok.stderr
    doc = json.loads(ok.stdout)
    assert doc["orders_total"] == doc["orders_done"] == 2 and doc["status"] == "optimal"
    bad = cli("optimize", "polar", "--max-orders", "0")
    assert bad.returncode == 2 and "--max-orders" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------------ static checks

def pendulum(upper: float, target: float, m=2.0, l=0.5):
    return make_model("pendulum", ["th"], parameters={"m": m, "l": l, "g": G},
                      kinetic="m*l**2*th_dot**2/2", potential="-m*g*l*cos(th)",
                      upper=[upper], lower=[-upper], start=[0.0], target=[target], joint_types=["revolute"])


def test_static_check_pendulum_needs_exactly_m_g_l_sin():
    """A pendulum hanging at th = 0 held at th = 1 rad needs m g l sin(1); a bound 0.1 % below
    is refused, 0.1 % above passes."""
    needed = 2.0 * G * 0.5 * math.sin(1.0)
    below = build_model(pendulum(0.999 * needed, 1.0))
    check = static_check(below)
    v = check.violation
    assert v is not None and v.joint == 0 and v.pose == "target"
    assert abs(v.needed - needed) <= 1e-12 * needed
    assert v.bound == pytest.approx(0.999 * needed, rel=1e-15)
    result = run_search(below)
    assert result.status == "infeasible_static" and result.best is None and result.orders == ()
    assert "joint 1 cannot hold the target pose" in result.message
    above = dataclasses.replace(below, model=dataclasses.replace(
        below.model, bounds=ActuatorBounds(upper=(1.001 * needed,), lower=(-1.001 * needed,))))
    assert static_check(above).feasible and not static_check(above).path_warnings


def test_static_check_warns_on_the_segment_only():
    """Swinging from 0 to 2.5 rad passes horizontal (m g l) although both ends need less
    (m g l sin 2.5 = 0.6 m g l): a warning at the sampled pose nearest pi/2, not a refusal."""
    mgl = 2.0 * G * 0.5
    compiled = build_model(pendulum(0.8 * mgl, 2.5))
    check = static_check(compiled)
    assert check.feasible
    (w,) = check.path_warnings
    assert w.pose == "path" and w.joint == 0
    assert abs(w.needed - mgl * math.sin(w.q[0])) <= 1e-12 * mgl
    assert abs(w.q[0] - math.pi / 2) <= 2.5 / 63 / 2 + 1e-12
    assert w.needed > 0.99 * mgl


def test_static_check_planar2r_shoulder_closed_form(compiled_models):
    """planar2r's target (0, pi/2): the shoulder holds link 1 horizontal and link 2 upright,
    g (m1 l1/2 + m2 l1) = 9.81 * 16 = 156.96 N m; a bound of 156 N m cannot."""
    base = compiled_models("planar2r")
    tau1 = G * (20.0 * 0.4 + 10.0 * 0.8)
    model = dataclasses.replace(base.model, bounds=ActuatorBounds(upper=(156.0, 150.0), lower=(-156.0, -150.0)))
    check = static_check(dataclasses.replace(base, model=model))
    v = check.violation
    assert v is not None and v.joint == 0 and v.pose == "target"
    assert abs(v.needed - tau1) <= 1e-9 * tau1 and v.bound == 156.0
    assert abs(check.forces[-1][1]) <= 1e-9  # link 2 upright: no elbow torque
    assert static_check(base).feasible


def test_cli_infeasible_static_json_and_text(tmp_path, cli):
    needed = 2.0 * G * 0.5 * math.sin(1.0)
    path = tmp_path / "pendulum.toml"
    path.write_text(f"""
[model]
name = "pendulum_weak"
coordinates = ["th"]
joints = ["revolute"]
[parameters]
m = 2.0
l = 0.5
g = {G}
[energy]
kinetic = "m*l**2*th_dot**2/2"
potential = "-m*g*l*cos(th)"
[actuators]
upper = [{0.999 * needed!r}]
lower = [{-0.999 * needed!r}]
[task]
start = [0.0]
target = [1.0]
""")
    proc = cli("optimize", str(path), "--json", "--csv", tmp_path / "orders.csv", "--stream", tmp_path / "s.jsonl")
    assert proc.returncode == 1, proc.stderr
    assert (tmp_path / "orders.csv").read_text().splitlines() == ["order,start,switch,final,T,status"]
    assert len((tmp_path / "s.jsonl").read_text().splitlines()) == 1  # the header: nothing was searched
    doc = json.loads(proc.stdout)
    assert doc["status"] == "infeasible_static" and doc["best"] is None and doc["orders"] == []
    assert doc["joint"] == 1 and abs(doc["needed"] - needed) <= 1e-12 * needed
    assert doc["bound"] == 0.999 * needed
    text = cli("optimize", str(path))
    assert text.returncode == 1
    assert text.stdout.strip().splitlines() == [f"infeasible_static: {doc['message']}"]
    assert "N m" in text.stdout


# ------------------------------------------------------- stream, time limit, resume

@pytest.fixture(scope="module")
def cylindrical_reference(compiled_models):
    compiled = compiled_models("cylindrical")
    return compiled, run_search(compiled, FAST)


def interrupt_after(k):
    def progress(done, total, res):
        if done >= k:
            raise KeyboardInterrupt
    return progress


def test_interrupt_then_resume_equals_an_uninterrupted_run(cylindrical_reference, tmp_path):
    compiled, reference = cylindrical_reference
    stream, table = tmp_path / "run.jsonl", tmp_path / "run.csv"
    stopped = run_search(compiled, FAST, CampaignConfig(stream=stream, csv=table), progress=interrupt_after(2))
    assert stopped.status == "interrupted" and stopped.orders_done == 2 and stopped.orders_total == 6
    lines = stream.read_text().splitlines()
    assert len(lines) == 3  # header + the two finished orders, each flushed as it ended
    rows = table.read_text().splitlines()
    assert rows[0] == "order,start,switch,final,T,status" and len(rows) == 3
    assert [float(r.split(",")[4]) for r in rows[1:]] == pytest.approx([o.T for o in reference.orders[:2]],
                                                                        rel=1e-11)
    assert stopped.best is not None and stopped.best.T == min(o.T for o in reference.orders[:2])
    resumed = run_search(compiled, FAST, CampaignConfig(resume=stream))
    assert resumed.status == "optimal" and resumed.resumed == 2 and resumed.orders_done == 6
    assert same_json(comparable(resumed.orders), comparable(reference.orders))
    assert same_json(comparable([resumed.best]), comparable([reference.best]))
    assert len(stream.read_text().splitlines()) == 7  # the resumed run appended the other four


def test_time_limit_then_resume_equals_an_uninterrupted_run(cylindrical_reference, tmp_path):
    compiled, reference = cylindrical_reference
    stream = tmp_path / "run.jsonl"
    first = run_search(compiled, FAST, CampaignConfig(stream=stream, time_limit=1e-3))
    assert first.status == "time_limit" and first.orders_done < 6 and first.orders_total == 6
    with open(stream, "a") as fh:  # a run killed while writing a line
        fh.write('{"index": 5, "order": [3, 2')
    again = run_search(compiled, FAST, CampaignConfig(stream=stream, resume=stream, time_limit=1e-3))
    assert again.resumed == first.orders_done  # the cut line is ignored
    assert again.orders_done >= first.orders_done
    final = run_search(compiled, FAST, CampaignConfig(resume=stream))
    assert final.status == "optimal" and final.orders_done == 6
    assert same_json(comparable(final.orders), comparable(reference.orders))
    assert all(json.loads(line) for line in stream.read_text().splitlines())


def test_resume_of_another_search_is_a_one_line_error(cylindrical_reference, tmp_path, compiled_models, cli):
    compiled, _ = cylindrical_reference
    stream = tmp_path / "run.jsonl"
    run_search(compiled, FAST, CampaignConfig(stream=stream), progress=interrupt_after(1))
    default = SynthesisConfig().scan_points
    with pytest.raises(CampaignError, match=rf"settings\.scan_points is 11 in the file, {default} here"):
        run_search(compiled, SynthesisConfig(), CampaignConfig(resume=stream))
    with pytest.raises(CampaignError, match="another model"):
        run_search(compiled_models("polar"), FAST, CampaignConfig(resume=stream))
    moved = dataclasses.replace(compiled, model=dataclasses.replace(
        compiled.model, task=dataclasses.replace(compiled.model.task, target=(2.0, 1.0, 0.4))))
    with pytest.raises(CampaignError, match="task or bounds"):
        run_search(moved, FAST, CampaignConfig(resume=stream))
    proc = cli("optimize", "cylindrical", "--resume", str(stream))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "settings.scan_points" in proc.stderr


def _sigint_after_first_order(tmp_path, *extra):
    stream = tmp_path / "int.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "dyngen", "optimize", "planar3", "--json", "--stream", str(stream),
                             *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if stream.exists() and len(stream.read_text().splitlines()) >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err, stream


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_prints_the_best_so_far_and_exits_130(tmp_path, workers):
    code, out, err, stream = _sigint_after_first_order(tmp_path, "--workers", workers)
    assert code == 130, err
    assert "Traceback" not in err
    doc = json.loads(out)
    assert doc["status"] == "interrupted" and 1 <= doc["orders_done"] < 6 and doc["orders_total"] == 6
    assert len(stream.read_text().splitlines()) == 1 + doc["orders_done"]


# ------------------------------------------------------------------------------ progress

def test_progress_bar_on_stderr_keeps_json_pure(cli):
    proc = cli("optimize", "polar", "--json", "--progress", "--scan-points", "11")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["best"]["order"] == [1, 2] and doc["orders_done"] == 2
    assert "polar: 2 orders" in proc.stderr and "2/2" in proc.stderr and "best T = 2.1147 s" in proc.stderr
    quiet = cli("optimize", "polar", "--json", "--scan-points", "11")  # stderr is a pipe: no bar
    assert quiet.stderr == "" and json.loads(quiet.stdout)["best"]["T"] == doc["best"]["T"]


def test_bad_time_limit_is_a_one_line_error(cli):
    for value in ("0", "-1", "nan", "inf"):
        proc = cli("optimize", "polar", "--time-limit", value)
        assert proc.returncode == 2 and "--time-limit" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------------------- workers

def test_workers_give_the_serial_result(cylindrical_reference):
    compiled, reference = cylindrical_reference
    for chunk in (None, 4):
        parallel = run_search(compiled, dataclasses.replace(FAST, workers=2), CampaignConfig(chunk=chunk))
        assert same_json(comparable(parallel.orders), comparable(reference.orders))
        assert parallel.status == "optimal"


def test_synthesize_is_the_entry_point(compiled_models):
    result = synthesize(compiled_models("polar"), config=FAST)
    assert result.status == "optimal" and result.orders_total == 2
    assert result.best.order == (0, 1) and abs(result.best.T - 2.1147) < 1e-4


def test_unwritable_stream_or_csv_is_a_one_line_error_before_the_search(cli, tmp_path):
    for flag in ("--stream", "--csv"):
        proc = cli("optimize", "polar", flag, tmp_path / "missing" / "out.txt")
        assert proc.returncode == 2 and proc.stdout == ""
        assert proc.stderr.startswith(f"dyngen optimize: error: {flag} ") and "cannot write" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
