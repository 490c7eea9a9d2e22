"""FMI compliance of each built FMU (orchestration.interop.compliance) and of its command line."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from orchestration.interop import compliance
from orchestration.interop.fmus import ensure_built

#: Every test here builds the FMUs and runs the compliance checks on them.
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
NAMES = ["plant", "deflection", "controller"]
HOUR = 3600.0  # [s]


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.fixture(scope="module")
def results(fmus):
    """name -> {check: CheckResult}, every check run once per FMU (workers in subprocesses)."""
    return {name: {r.check: r for r in compliance.check_fmu(fmus[name])} for name in NAMES}


def _assert_ok(result):
    assert result.ok, f"{result.check}: " + "; ".join(result.problems)
    assert result.problems == []


@pytest.mark.parametrize("name", NAMES)
def test_every_check_runs_in_table_order(results, name):
    """check_fmu returns one result per column of the table, in order."""
    assert list(results[name]) == list(compliance.CHECKS)


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_and_fmutool_check_report_nothing(results, name):
    """fmpy.validation.validate_fmu and fmutool -check find no problem."""
    _assert_ok(results[name]["fmpy validate"])
    _assert_ok(results[name]["fmutool -check"])


@pytest.mark.parametrize("name, stop_s", [("plant", 300 * HOUR), ("deflection", 1 * HOUR),
                                          ("controller", 300 * HOUR)])
def test_default_experiment_is_sensible(results, name, stop_s):
    """DefaultExperiment from t = 0 at the project's 60 s step: the plant and controller over
    the paper's 300 h cooldown, the algebraic estimator over 1 h; whole numbers of steps."""
    result = results[name]["default experiment"]
    _assert_ok(result)
    assert (result.data["start_s"], result.data["stop_s"], result.data["step_s"]) == (
        0.0, stop_s, 60.0)
    assert result.data["steps"] == round(stop_s / 60.0)


@pytest.mark.parametrize("name", NAMES)
def test_libcosim_loads_lists_the_model_description_variables_and_steps(results, fmus, name):
    """libcosim loads the FMU, lists exactly the modelDescription's variables (name, value
    reference, type, causality, variability) and runs 3 steps of 60 s to t = 180e9 ns."""
    from fmpy import read_model_description

    result = results[name]["libcosim"]
    _assert_ok(result)
    assert result.data["n_variables"] == len(read_model_description(
        str(fmus[name])).modelVariables)
    assert result.data["time_ns"] == 3 * 60 * 10**9
    assert result.data["n_real_outputs"] > 0


@pytest.mark.parametrize("name", NAMES)
def test_simulate_fmu_runs_the_default_experiment_to_its_stop_time(results, name):
    """fmpy.simulate_fmu(path) with no arguments reaches stopTime, every value finite."""
    result = results[name]["simulate_fmu"]
    _assert_ok(result)
    assert result.data["t_end_s"] == results[name]["default experiment"].data["stop_s"]
    assert result.data["rows"] > 1


def test_plant_default_experiment_is_a_cooldown(results):
    """Heaters off (start values) for 300 h: every zone cools by more than 100 K, stays above
    ambient (298.15 K), and no heater energy is delivered (exactly zero: the heater-energy
    accumulator integrates P dt sum(u) in closed form)."""
    data = results["plant"]["simulate_fmu"].data
    for z in range(1, 21):
        first, last = data["first"][f"T_zone_{z}"], data["last"][f"T_zone_{z}"]
        assert 298.15 < last < first - 100.0, z
    assert data["last"]["E_loss"] > 1e10
    assert data["last"]["E_heater"] == 0.0


def test_controller_default_experiment_follows_the_core(results, fmus):
    """With the start values held for 300 h (the zone temperatures right after a hot
    shutdown, their deflection estimate, 0 W power feedback) the last sample equals
    turbineshell.core.controller (the FMU's default, robust, parameters) fed the same
    values at the same communication points (fmpy's default output interval, one
    controller sample each, the observer predicting over every 60 s period between
    them): the same references and commands, relay closings and latched heater faults;
    and the thermocouple check has flagged every thermocouple by the tenth sample
    (readings that never move: frozen, or jumping against the cooling model first)."""
    import numpy as np
    from fmpy import read_model_description

    from turbineshell.core.controller import CascadedController, controller_preset

    # the Real inputs (the operator's Boolean supervisor_reset starts false: no reset)
    start = {v.name: float(v.start) for v in read_model_description(fmus["controller"])
             .modelVariables if v.causality == "input" and v.type == "Real"}
    t_zone = np.array([[start[f"T_zone_{z}"]] for z in range(1, 21)])
    y_est = np.array([[start[f"y_est_{j}"]] for j in range(1, 11)])
    t_blanket = np.array([[start[f"T_blanket_{z}"]] for z in range(1, 21)])
    assert t_zone.min() > 550.0
    np.testing.assert_array_equal(t_zone[10:], t_zone[:10])  # d11: halves equal at shutdown
    run = results["controller"]["simulate_fmu"].data
    data = run["last"]
    points = run["time_s"][:-1]  # every communication point but the end time
    ctrl = CascadedController(controller_preset())
    held, ops = np.zeros(20, bool), np.zeros(20)
    for t in points:
        cmd = ctrl.execute(t_zone, y_est, drawing=np.zeros((20, 1), bool),
                           t_blanket_K=t_blanket, time_s=t)[:, 0].copy()
        ops += cmd > held
        held = cmd
    zones = range(1, 21)
    np.testing.assert_allclose([data[f"T_ref_{z}"] for z in zones], ctrl.references[:, 0],
                               rtol=1e-12)
    assert [data[f"heater_cmd_{z}"] for z in zones] == cmd.astype(float).tolist()
    assert [data[f"relay_operations_{z}"] for z in zones] == ops.tolist()
    assert [data[f"heater_fault_{z}"] for z in zones] == (
        ctrl.fault_kind[:, 0] != 0).astype(float).tolist()
    flagged_at = ctrl.sensor_detection_time_s[:, 0]
    assert [data[f"tc_fault_time_{z}"] for z in zones] == flagged_at.tolist()
    assert (flagged_at <= points[10]).all()  # every one, by the flatline test at the latest
    assert not cmd.any()


def _without_default_experiment(src: Path, dst: Path) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data = re.sub(rb"\s*<DefaultExperiment[^>]*/>", b"", data)
            zout.writestr(info, data)


def test_command_prints_the_table_and_names_each_failure(fmus, tmp_path):
    """``python -m orchestration.interop.compliance --fmu-dir DIR``: the good FMU passes, a copy
    without DefaultExperiment and a file that is not a zip fail, each failure named
    with its check; exit status 1 (0 for the good FMU alone)."""
    good = tmp_path / fmus["deflection"].name
    good.write_bytes(fmus["deflection"].read_bytes())
    _without_default_experiment(good, tmp_path / "NoExperiment.fmu")
    (tmp_path / "Garbage.fmu").write_bytes(b"not a zip file" * 20)
    cmd = [sys.executable, "-m", "orchestration.interop.compliance", "--fmu-dir", str(tmp_path)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    out = proc.stdout
    header = out.splitlines()[0].split()
    assert header[0] == "FMU" and "libcosim" in header and "simulate_fmu" in header
    row = next(line for line in out.splitlines() if line.startswith(good.name))
    assert row.count("ok") == len(compliance.CHECKS) and "FAIL" not in row
    assert ("NoExperiment.fmu: default experiment: no <DefaultExperiment> in "
            "modelDescription.xml") in out
    for check in compliance.CHECKS:
        assert f"Garbage.fmu: {check}: " in out
    assert "3 FMUs checked: 2 fail" in out
    assert "Traceback" not in proc.stdout + proc.stderr

    proc = subprocess.run(cmd[:-2] + [str(good)], capture_output=True, text=True, cwd=REPO,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 FMUs checked: all pass" in proc.stdout
