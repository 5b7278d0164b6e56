"""The exported C controller: strict C99, the law in closed loop against the P0 prediction,
zero-travel joints held, faults, and sensitivity to a payload error (issue: export)."""
from __future__ import annotations

import ctypes
import dataclasses
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from dyngen.closedloop import ClosedLoopConfig, closedloop, closedloop_library, parse_perturbation
from dyngen.export import controller_spec, export_controller
from dyngen.model import Task
from dyngen.shoot import shoot

pytestmark = pytest.mark.compiler
CC = shutil.which("cc") or shutil.which("gcc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


@pytest.fixture(scope="module")
def polar_p0(compiled_models):
    """The polar P0-control (order (1,2), p = 1.0005 rad) solved by shooting."""
    compiled = compiled_models("polar")
    solved = shoot(compiled, (0, 1), (1.00046,))
    assert solved.feasible
    return compiled, solved.control


@pytest.fixture(scope="module")
def nominal(polar_p0):
    compiled, control = polar_p0
    return {period: closedloop(compiled, control, config=ClosedLoopConfig(period=period))
            for period in (1e-4, 1e-3)}


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_exported_files_are_strict_c99_and_two_models_link_together(polar_p0, compiled_models, tmp_path):
    compiled, control = polar_p0
    puma = compiled_models("puma560")
    puma_control = shoot(puma, (0, 1, 2), (0.5, -0.25)).control
    export_controller(compiled, control, tmp_path)
    export_controller(puma, puma_control, tmp_path)
    sources = sorted(tmp_path.glob("*.c"))
    assert {p.name for p in sources} == {"polar_pcontrol.c", "polar_pcontrol_dynamics.c",
                                         "puma560_pcontrol.c", "puma560_pcontrol_dynamics.c"}
    for src in sources:
        proc = subprocess.run([CC, *STRICT, "-fPIC", "-c", str(src), "-o", str(src.with_suffix(".o"))],
                              capture_output=True, text=True)
        assert proc.returncode == 0 and proc.stderr == "", f"{src.name}: {proc.stderr}"
    lib = tmp_path / "libboth.so"
    proc = subprocess.run([CC, "-shared", "-o", str(lib), *[str(s.with_suffix(".o")) for s in sources], "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    nm = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
    for name in ("polar_pcontrol_step", "puma560_pcontrol_step", "polar_pcontrol_init"):
        assert f" T {name}\n" in nm
    header = (tmp_path / "polar_pcontrol.h").read_text()
    assert "#include" not in header  # the header stands alone
    for constant in ("polar_pcontrol_switch_values", "polar_pcontrol_upper", "polar_pcontrol_order"):
        assert constant in header
    code = (tmp_path / "polar_pcontrol.c").read_text()
    assert "malloc" not in code and "#include <math.h>" in code


def test_closed_loop_at_1e4_matches_the_p0_prediction(nominal):
    rep = nominal[1e-4]
    for run in (rep.threshold, rep.time_scheduled):
        assert run.status.name == "DONE"
        assert abs(run.error_T) <= 1e-3, run.policy
        assert np.max(np.abs(run.error_final)) <= 1e-3, run.policy
    assert np.max(np.abs(rep.threshold.final - np.array([2.0, 1.0]))) <= 1e-3


def test_closed_loop_at_1e3_within_the_latency_bound(polar_p0, nominal):
    """Each event is seen up to one period late: |dT| <= 3 periods, and |dF_i| <= 2 period v_max
    with v_max the largest joint speed of the prediction (docs/DESIGN.md, exported controller)."""
    compiled, control = polar_p0
    from dyngen.simulate import Simulator

    spec = controller_spec(compiled, control)
    traj = Simulator(compiled).run(control, sample_times=np.linspace(0, spec.T, 2001)).trajectory
    v_max = float(np.max(np.abs(traj.qdot)))
    for period, rep in nominal.items():
        run = rep.threshold
        assert abs(run.error_T) <= 3 * period, (period, run.error_T)
        assert np.all(np.abs(run.error_final) <= 2 * period * v_max), (period, run.error_final, v_max)
    # the error is first order in the period: ten times the period, about ten times the error
    ratio = nominal[1e-3].threshold.max_error_final / nominal[1e-4].threshold.max_error_final
    assert 3 < ratio < 30, ratio


def test_zero_travel_joint_is_held_throughout(compiled_models):
    base = compiled_models("polar")
    model = dataclasses.replace(base.model, task=Task(start=(0.0, 0.0), target=(0.5, 0.0),
                                                      tolerance=(0.01, 0.01)))
    compiled = dataclasses.replace(base, model=model)
    solved = shoot(compiled, (0,), ())
    assert solved.feasible
    rep = closedloop(compiled, solved.control, config=ClosedLoopConfig(period=1e-3))
    run = rep.threshold
    assert run.status.name == "DONE"
    # q2 held at 0 m against the centrifugal force; what moves it is the holding force kept
    # constant over each 1 ms period while q1dot grows (about 1e-6 m), which the PD hold corrects
    assert np.max(np.abs(run.q[:, 1])) < 1e-5
    assert abs(run.final[0] - 0.5) < 2e-3
    # the holding force is the centrifugal force (m2 q2 + M (q2 + a)) q1dot^2 = 100 q1dot^2 (eq. 10)
    moving = run.qdot[:, 0] > 0.05
    np.testing.assert_allclose(run.R[moving, 1], -100.0 * run.qdot[moving, 0] ** 2, rtol=0.05, atol=1.0)


def _controller(compiled, control):
    spec = controller_spec(compiled, control)
    lib = closedloop_library(compiled, spec, compiled)
    state = ctypes.create_string_buffer(lib.dyngen_pcontrol_state_size())
    D = ctypes.c_double * compiled.model.n
    lib.polar_pcontrol_step.restype = ctypes.c_int
    lib.polar_pcontrol_step.argtypes = [ctypes.c_void_p, ctypes.c_double, D, D, D]
    lib.polar_pcontrol_init(state)
    return lib, state, D


def test_fault_codes_on_non_finite_input_and_time_going_back(polar_p0):
    compiled, control = polar_p0
    lib, state, D = _controller(compiled, control)
    R = D()
    assert lib.polar_pcontrol_step(state, 0.0, D(0.0, 0.0), D(0.0, 0.0), R) == 0
    assert list(R) == [600.0, pytest.approx(0.0, abs=1e-9)]  # joint 1 pushes, joint 2 held at rest
    assert lib.polar_pcontrol_step(state, 0.001, D(float("nan"), 0.0), D(0.0, 0.0), R) == -1
    assert list(R) == [0.0, 0.0]
    assert lib.polar_pcontrol_step(state, 0.002, D(0.0, 0.0), D(0.0, 0.0), R) == -1  # latched
    lib.polar_pcontrol_init(state)
    assert lib.polar_pcontrol_step(state, 0.0, D(0.0, 0.0), D(0.0, float("inf")), R) == -1
    lib.polar_pcontrol_init(state)
    assert lib.polar_pcontrol_step(state, float("nan"), D(0.0, 0.0), D(0.0, 0.0), R) == -1
    lib.polar_pcontrol_init(state)
    assert lib.polar_pcontrol_step(state, 1.0, D(0.0, 0.0), D(0.0, 0.0), R) == 0
    assert lib.polar_pcontrol_step(state, 0.5, D(0.0, 0.0), D(0.0, 0.0), R) == -2


def test_payload_error_moves_f_less_with_threshold_switching(polar_p0):
    """+-10 % payload M: switching at the measured thresholds keeps F closer to q^f than
    switching at the predicted times (measured: about 0.012 against 0.065)."""
    compiled, control = polar_p0
    for text in ("M=+10%", "M=-10%"):
        rep = closedloop(compiled, control, config=ClosedLoopConfig(period=1e-4),
                         perturbation=parse_perturbation(text, compiled.model))
        assert rep.threshold.status.name == rep.time_scheduled.status.name == "DONE"
        assert rep.threshold.max_error_final < 0.5 * rep.time_scheduled.max_error_final, text


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "dyngen", *args], capture_output=True, text=True)


def test_cli_export_from_shoot_json_and_closedloop_json(tmp_path):
    shot = _cli("shoot", "polar", "--order", "1,2", "--start", "1.00046", "--json")
    assert shot.returncode == 0, shot.stderr
    (tmp_path / "shoot.json").write_text(shot.stdout)
    out = _cli("export", "polar", "--output", str(tmp_path / "c"), "--from", str(tmp_path / "shoot.json"), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["order"] == [1, 2] and doc["switch"] == json.loads(shot.stdout)["switch"]
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == [
        "polar_pcontrol.c", "polar_pcontrol.h", "polar_pcontrol_dynamics.c", "polar_pcontrol_dynamics.h"]
    loop = _cli("closedloop", "polar", "--from", str(tmp_path / "shoot.json"), "--period", "1e-4", "--json")
    assert loop.returncode == 0, loop.stderr
    rep = json.loads(loop.stdout)
    assert abs(rep["threshold"]["error_T"]) < 1e-3 and rep["threshold"]["max_error_final"] < 1e-3


@pytest.mark.parametrize("args, needle", [
    (["closedloop", "polar", "--period", "nan"], "--period"),
    (["closedloop", "polar", "--period", "-1"], "--period"),
    (["closedloop", "polar", "--perturb", "mass=+10%"], "not a parameter"),
    (["closedloop", "polar", "--perturb", "M=lots"], "expected name=+N%"),
    (["closedloop", "polar", "--perturb", "M=-100%"], "> 0"),
    (["export", "polar", "--output", "/dev/null/x", "--order", "1,2", "--start", "1.0", "--switch", "1.1,0.3"],
     "--output"),
    (["export", "polar", "--output", "OUT", "--from", "missing.json"], "no such file"),
    (["export", "polar", "--output", "OUT", "--order", "1,2", "--start", "1.0", "--switch", "3.0,0.3"],
     "travel"),
])
def test_cli_bad_input_is_one_line(args, needle, tmp_path):
    args = [str(tmp_path / a) if a in ("OUT", "missing.json") else a for a in args]
    proc = _cli(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_no_motion_task_exports_strict_c_and_holds_still(compiled_models, tmp_path):
    """start == target: an empty start order still gives strict C99, and the closed loop is
    done at once with T = 0 and the arm held at q^0."""
    base = compiled_models("polar")
    model = dataclasses.replace(base.model, task=Task(start=(0.3, 0.2), target=(0.3, 0.2), tolerance=(0.01, 0.01)))
    compiled = dataclasses.replace(base, model=model)
    from dyngen.simulate import PControl

    control = PControl((), (), (0.3, 0.2))
    export_controller(compiled, control, tmp_path)
    src = tmp_path / "polar_pcontrol.c"
    proc = subprocess.run([CC, *STRICT, "-c", str(src), "-o", str(tmp_path / "p.o")], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    rep = closedloop(compiled, control)
    for run in (rep.threshold, rep.time_scheduled):
        assert run.status.name == "DONE" and run.T == 0.0
        np.testing.assert_allclose(run.final, [0.3, 0.2], atol=1e-12)


def test_damaged_closed_loop_library_is_rebuilt(polar_p0):
    """The closed-loop library is verified like a model's: a truncated copy in the cache is
    rebuilt (one warning), and the rerun gives the same closed loop."""
    compiled, control = polar_p0
    config = ClosedLoopConfig(period=1e-3)
    first = closedloop(compiled, control, config=config).threshold
    spec = controller_spec(compiled, control)
    from pathlib import Path

    import dyngen.cache as cache

    lib_path = Path(closedloop_library(compiled, spec, compiled)._name)
    assert lib_path.exists() and "closedloop" in lib_path.name
    cache._HANDLES.pop(lib_path)
    data = lib_path.read_bytes()  # a new, truncated file in its place (the loaded one stays mapped)
    damaged = lib_path.with_name("damaged.tmp")
    damaged.write_bytes(data[: len(data) // 2])
    damaged.replace(lib_path)
    with pytest.warns(Warning, match="rebuilding"):
        closedloop_library(compiled, spec, compiled)
    again = closedloop(compiled, control, config=config).threshold
    assert again.T == first.T and np.array_equal(again.final, first.final)


def test_from_file_order_is_checked_in_1_based_terms(tmp_path):
    """A `--from` file's order is in the CLI's numbering (from 1) and its error says so."""
    bad = tmp_path / "bad.json"
    bad.write_text('{"order": [0, 5], "start": [1.0], "switch": [1.1, 0.3]}')
    proc = _cli("export", "polar", "--output", str(tmp_path / "c"), "--from", str(bad))
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"dyngen export: error: --from {bad}: `order` [0, 5] must be a permutation "
                                   "of the moving joints [1, 2] (numbered from 1)")
