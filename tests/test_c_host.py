"""The C host (hosts/c/fmi2_host.c) runs the three FMUs outside any Python host.

The host is compiled with gcc (warnings are errors) and run in subprocesses with the
libpython preload recipe of ``hosts/c/run_host.sh`` for this interpreter; its CSV is
compared with the same FMU under fmpy (plant) or with the physics core (deflection,
controller). Without gcc the tests skip, except in CI (``CI`` or
``TURBINESHELL_REQUIRE_C_HOST=1``, which ``.ci/run`` exports), where they fail.
"""

from __future__ import annotations

import csv
import io
import math
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestration.cosim.fmi import FmuInstance
from orchestration.interop.fmus import ensure_built
from turbineshell.core import DeflectionModel, ShellParameters, ThermalModel, preset
from turbineshell.core.controller import (
    CascadedController,
    controller_preset,
)
from turbineshell.fmu.build import GUARD_HEADERS

#: The C host: compiled with gcc and run on the built FMUs.
pytestmark = pytest.mark.slow

HEATER_W = ShellParameters().heater_power_W  # rated power of the default preset [W]

REPO = Path(__file__).resolve().parents[1]
HOST_DIR = REPO / "hosts" / "c"
RUN_HOST = HOST_DIR / "run_host.sh"
#: The documented build line (hosts/c/README.md, Makefile) plus -Werror.
GCC_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2"]
ZONES = range(1, 21)
NODES = range(12)
STATIONS = range(1, 11)
H = 60.0  # communication step [s]


def _must_run() -> bool:
    ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
    return ci or os.environ.get("TURBINESHELL_REQUIRE_C_HOST") == "1"


def _unavailable(reason: str):
    if _must_run():
        pytest.fail(f"{reason}; the C host tests must run in CI "
                    "(CI or TURBINESHELL_REQUIRE_C_HOST=1 is set)")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """(host binary, gcc stderr): the host compiled with the documented flags."""
    gcc = shutil.which("gcc")
    if gcc is None:
        _unavailable("gcc not found: the C host cannot be compiled")
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    cmd = [gcc, *GCC_FLAGS, f"-I{GUARD_HEADERS}", "-o", str(exe),
           str(HOST_DIR / "fmi2_host.c"), "-ldl", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"{shlex.join(cmd)} failed:\n{proc.stderr}"
    return exe, proc.stderr


@pytest.fixture(scope="module")
def host(build):
    return build[0]


@pytest.fixture(scope="module")
def recipe(host):
    """LD_PRELOAD and PYTHONPATH for this interpreter, from ``run_host.sh --print-env``."""
    proc = subprocess.run([str(RUN_HOST), "--print-env"], capture_output=True, text=True,
                          env={**os.environ, "PYTHON": sys.executable}, timeout=60)
    if proc.returncode != 0:
        _unavailable(f"no libpython preload recipe for {sys.executable}: {proc.stderr.strip()}")
    env = {}
    for line in proc.stdout.splitlines():
        word, assignment = shlex.split(line)
        assert word == "export"
        key, _, value = assignment.partition("=")
        env[key] = value
    return env


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    """Each FMU unzipped once: name -> directory."""
    root = tmp_path_factory.mktemp("fmus")
    out = {}
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            z.extractall(root / name)
        out[name] = root / name
    return out


def _run(host, fmu, *args, env_extra=None, via_script=True, timeout=120):
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH")}
    env.update({"PYTHON": sys.executable, "FMI2_HOST": str(host)})
    env.update(env_extra or {})
    cmd = [str(RUN_HOST), str(fmu), *args] if via_script else [str(host), *args, str(fmu)]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)


def _csv(stdout: str) -> tuple[list[str], np.ndarray]:
    rows = list(csv.reader(io.StringIO(stdout)))
    return rows[0], np.array(rows[1:], dtype=float)


def _ok(proc) -> tuple[list[str], np.ndarray]:
    assert proc.returncode == 0, f"exit {proc.returncode}:\n{proc.stderr}"
    return _csv(proc.stdout)


# ---------------------------------------------------------------------- build, recipe, parser
def test_host_compiles_warning_free_with_gcc(build):
    """gcc -std=c99 -Wall -Wextra -Wpedantic -Werror: built, and not one diagnostic printed."""
    exe, diagnostics = build
    assert exe.is_file() and os.access(exe, os.X_OK)
    assert diagnostics == ""


def test_run_host_recipe_is_this_interpreters_libpython_and_site_packages(recipe):
    """LD_PRELOAD is this interpreter's shared libpython; PYTHONPATH holds its numpy."""
    lib = Path(recipe["LD_PRELOAD"].split()[0])
    assert lib.is_file() and lib.parent == Path(sysconfig.get_config_var("LIBDIR"))
    assert lib.name.startswith(sysconfig.get_config_var("LDLIBRARY"))
    numpy_home = Path(np.__file__).resolve().parents[1]
    assert numpy_home in [Path(p).resolve() for p in recipe["PYTHONPATH"].split(os.pathsep)]


def test_list_parses_every_scalar_variable_like_fmpy(host, unzipped, fmus):
    """--list (the host's own XML parser) gives fmpy's name, valueReference, type,
    causality and variability for every variable of every FMU, in order."""
    from fmpy import read_model_description

    for name, directory in unzipped.items():
        proc = _run(host, directory, "--list", via_script=False)
        assert proc.returncode == 0, proc.stderr
        rows = list(csv.reader(io.StringIO(proc.stdout)))
        assert rows[0] == ["name", "valueReference", "type", "causality", "variability"]
        md = read_model_description(str(fmus[name]))
        expected = [[v.name, str(v.valueReference), v.type, v.causality, v.variability]
                    for v in md.modelVariables]
        assert rows[1:] == expected, name


# ---------------------------------------------------------------------- results
def test_plant_one_hour_equals_fmpy_run_of_the_same_fmu(host, unzipped, fmus):
    """1 h (60 steps of 60 s) with heaters 3, 7 and 12 commanded on, heater 7 failed and
    an air gap on zone 5: every node, zone, rotor temperature equals fmpy's within 1e-9 K
    at every step, energies within 1e-9 relative, heater powers exactly."""
    settings = {"heater_cmd_3": True, "heater_cmd_7": True, "heater_cmd_12": True,
                "heater_failed_7": True, "contact_resistance_factor_5": 20.0}
    temps = ([f"T_zone_{z}" for z in ZONES] + [f"T_upper_{j}" for j in NODES]
             + [f"T_lower_{j}" for j in NODES] + ["T_rotor"])
    others = ["E_heater", "E_stored", "P_heater_3", "P_heater_7", "P_heater_12"]
    args = ["--steps", "60", "--step", "60", "--output", ",".join(temps + others)]
    for key, value in settings.items():
        args += ["--set", f"{key}={str(value).lower()}"]
    header, data = _ok(_run(host, unzipped["plant"], *args))
    assert header == ["time", *temps, *others]

    with FmuInstance(fmus["plant"], "fmpy-reference") as plant:
        plant.initialize(parameters=settings)
        port = plant.port(temps + others)
        expected = [port.pull().copy()]
        for k in range(60):
            plant.do_step(H * k, H)
            expected.append(port.pull().copy())
    expected = np.array(expected)

    np.testing.assert_array_equal(data[:, 0], H * np.arange(61))
    nt = len(temps)
    np.testing.assert_allclose(data[:, 1:nt + 1], expected[:, :nt], rtol=0, atol=1e-9)
    np.testing.assert_allclose(data[:, nt + 1:nt + 3], expected[:, nt:nt + 2], rtol=1e-9)
    np.testing.assert_array_equal(data[1:, nt + 3:], [[HEATER_W, 0.0, HEATER_W]] * 60)
    assert data[-1, 1 + 2] > data[0, 1 + 2]  # zone 3 heated: warmer after 1 h
    assert data[-1, nt + 1] == pytest.approx(2 * HEATER_W * 3600.0, rel=1e-12)  # E_heater [J]


@pytest.mark.parametrize("estimate_ends", [False, True])
def test_deflection_estimator_equals_core(host, unzipped, estimate_ends):
    """Given 24 node temperatures, y_station_1..10, y_mid and dT_element_1..5 equal
    turbineshell.core.DeflectionModel (1e-12 relative)."""
    j = np.arange(12)
    up, lo = 600.0 + 20.0 * np.sin(j), 590.0 + 15.0 * np.cos(1.3 * j)
    args = ["--steps", "1", "--set", f"estimate_end_nodes={str(estimate_ends).lower()}",
            "--output", ",".join([f"y_station_{s}" for s in STATIONS]
                                 + ["y_mid"] + [f"dT_element_{e}" for e in range(1, 6)])]
    for k in NODES:
        args += ["--set", f"T_upper_{k}={up[k]:.17g}", "--set", f"T_lower_{k}={lo[k]:.17g}"]
    _, data = _ok(_run(host, unzipped["deflection"], *args))

    p, _ = preset()
    model = DeflectionModel(p)
    if estimate_ends:
        up, lo = model.nodes_from_zones(np.concatenate([up[1:-1], lo[1:-1]]), 10)
    y, dt = model.deflection(up, lo), model.element_differentials(up, lo)
    assert data[-1, 0] == H
    np.testing.assert_allclose(data[-1, 1:12], y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(data[-1, 12:], dt, rtol=1e-12, atol=1e-12)
    assert 1e-5 < np.abs(y).max() < 1e-2  # a real deflection [m], not zeros


def test_controller_commands_equal_core(host, unzipped):
    """Zone temperatures 564..640 K and a deflection estimate of -0.09..+0.09 mm held for
    3 samples: heater commands, references, relay counts and latched feedback faults equal
    turbineshell.core.controller (the default robust parameters with the thermocouple
    check off: readings held apart from the plant contradict its observer, and
    tests/test_sensors.py covers the check), with both on and off
    commands among the 20 zones at the first sample; the power feedback stays 0 W, so
    every zone commanded on is latched failed at the next sample and commanded off, and
    no other zone is switched on (the default design has no loop under lost authority,
    which could switch a healthy zone on with that many zones out)."""
    t_zone = np.array([560.0 + 4.0 * z for z in ZONES])
    y_est = np.array([2e-5 * (s - 5.5) for s in STATIONS])
    outs = ([f"heater_cmd_{z}" for z in ZONES] + [f"T_ref_{z}" for z in ZONES]
            + [f"relay_operations_{z}" for z in ZONES] + [f"heater_fault_{z}" for z in ZONES])
    args = ["--steps", "3", "--output", ",".join(outs), "--set", "sensor_check=false"]
    args += [a for z in ZONES for a in ("--set", f"T_zone_{z}={t_zone[z - 1]:.17g}")]
    args += [a for s in STATIONS for a in ("--set", f"y_est_{s}={y_est[s - 1]:.17g}")]
    _, data = _ok(_run(host, unzipped["controller"], *args))

    ctrl = CascadedController(controller_preset(sensor_check=False))
    model = ThermalModel(ShellParameters())  # T_blanket starts at the hot-shutdown zones
    blanket = model.zone_temperatures(model.initial_state())
    held, ops, first = np.zeros(20, bool), np.zeros(20), None
    for k in range(3):
        cmd = ctrl.execute(t_zone[:, None], y_est[:, None], drawing=np.zeros((20, 1), bool),
                           t_blanket_K=blanket, time_s=k * H)[:, 0].copy()
        first = cmd if first is None else first
        ops += cmd > held
        held = cmd
        row = data[k + 1]
        np.testing.assert_array_equal(row[1:21], cmd)
        np.testing.assert_allclose(row[21:41], ctrl.references[:, 0], rtol=1e-12)
        np.testing.assert_array_equal(row[41:61], ops)
        np.testing.assert_array_equal(row[61:81], ctrl.out_of_allocation[:, 0])
    assert 0 < first.sum() < 20
    np.testing.assert_array_equal(ctrl.out_of_allocation[:, 0], first)  # latched failed
    assert not held.any()  # every latched zone commanded off, none other switched on


# ---------------------------------------------------------------------- failures
BAD_INPUTS = {
    "plant": ("contact_resistance_factor_7=0", "fmi2SetReal(contact_resistance_factor_7 = 0)",
              "'contact_resistance_factor_7' = 0 is invalid: allowed range [0.001, 10000]"),
    "deflection": ("T_upper_3=-5", "fmi2SetReal(T_upper_3 = -5)",
                   "input 'T_upper_3' = -5 is invalid: allowed range [200, 1500]"),
    "controller": ("T_zone_3=-5", "fmi2SetReal(T_zone_3 = -5)",
                   "input 'T_zone_3' = -5 is invalid: allowed range [200, 1500]"),
}


@pytest.mark.parametrize("name", list(BAD_INPUTS))
def test_bad_value_fails_naming_the_call(host, unzipped, name):
    """A value the FMU rejects: exit 1 and a message naming the call, the logged error
    and the value; by default the fmi2SetReal that the FMU logged an error for, with
    --ignore-logged-errors the fmi2DoStep that returned fmi2Discard."""
    setting, call, logged = BAD_INPUTS[name]
    proc = _run(host, unzipped[name], "--steps", "3", "--set", setting)
    assert proc.returncode == 1
    assert f"fmi2_host: {call} returned fmi2OK but the FMU logged fmi2Error" in proc.stderr
    assert logged in proc.stderr
    assert proc.stdout == ""  # failed during initialisation: no CSV

    proc = _run(host, unzipped[name], "--steps", "3", "--set", setting,
                "--ignore-logged-errors")
    assert proc.returncode == 1
    assert "fmi2_host: fmi2DoStep(t=0, h=60) returned fmi2Discard" in proc.stderr
    assert "refused (fmi2Discard)" in proc.stderr and logged in proc.stderr
    assert len(proc.stdout.splitlines()) == 2  # header and the row at t = 0 only


def test_bad_command_line_is_a_usage_error_before_the_fmu_is_loaded(host, unzipped):
    """Unknown variables, an output set, a value of the wrong type: exit 2 naming the
    problem, checked before dlopen (so even without the libpython preload)."""
    cases = [
        (["--output", "y_mid,y_nowhere"], "--output: no variable 'y_nowhere' in"),
        (["--set", "T_nowhere=600"], "--set T_nowhere=600: no variable 'T_nowhere'"),
        (["--set", "y_mid=0"], "--set y_mid=0: 'y_mid' is a continuous output"),
        (["--set", "estimate_end_nodes=maybe"], '"maybe" is not a Boolean'),
        (["--set", "T_upper_1=hot"], '"hot" is not a Real'),
        (["--steps", "-1"], '--steps: "-1" is not an integer >= 0'),
    ]
    for args, message in cases:
        proc = _run(host, unzipped["deflection"], *args, via_script=False)
        assert proc.returncode == 2, (args, proc.stderr)
        assert message in proc.stderr, (args, proc.stderr)
        assert proc.stdout == ""


def test_without_libpython_preload_dlopen_fails_with_the_documented_error(host, unzipped,
                                                                         recipe):
    """No LD_PRELOAD: exit 3, dlopen names the unresolved Python symbol (pythonfmu #202).

    The FMI guard (TurbineShellPlant.so) loads; pythonfmu's binary behind it does not,
    which the guard reports from fmi2Instantiate."""
    proc = _run(host, unzipped["plant"], "--steps", "1", via_script=False,
                env_extra={"PYTHONPATH": recipe["PYTHONPATH"]})
    assert proc.returncode == 3
    assert "TurbineShellPlant.pythonfmu.so: undefined symbol: _Py_NoneStruct" in proc.stderr
    assert "LD_PRELOAD" in proc.stderr and proc.stdout == ""


def test_run_host_unzips_an_fmu_file_and_removes_the_copy(host, fmus, tmp_path):
    """run_host.sh on the .fmu itself: results as from the unzipped directory, and its
    temporary extraction is gone afterwards."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    header, data = _ok(_run(host, fmus["deflection"], "--steps", "2", "--output", "y_mid",
                            env_extra={"TMPDIR": str(tmp)}))
    assert header == ["time", "y_mid"]
    np.testing.assert_array_equal(data[:, 0], [0.0, H, 2 * H])
    assert np.isfinite(data).all()
    assert list(tmp.iterdir()) == []


@pytest.mark.parametrize("name", ["plant", "deflection", "controller"])
def test_normal_exit_no_longer_aborts(host, unzipped, recipe, name):
    """pythonfmu #228: with --normal-exit (dlclose + return from main) pythonfmu's binary
    alone aborts at every exit ('free(): corrupted unsorted chunks': its library
    destructor resets a shared_ptr its atexit handler destroyed before). The FMI guard
    resets it first, so the normal exit is clean, with the output of the _exit path."""
    args = ["--steps", "3"]
    if name == "deflection":
        args += ["--output", "y_mid,dT_element_3", "--set", "T_upper_5=650"]
    default = _run(host, unzipped[name], *args, via_script=False, env_extra=recipe)
    for _ in range(3):  # unguarded: 5 aborts in 5 runs
        normal = _run(host, unzipped[name], *args, "--normal-exit", via_script=False,
                      env_extra=recipe)
        assert default.returncode == 0, default.stderr
        assert normal.returncode == 0, normal.stderr
        assert normal.stdout == default.stdout
    if name != "deflection":
        return
    _, data = _csv(default.stdout)
    assert data.shape == (4, 3) and math.isfinite(data[-1, 1]) and data[-1, 2] > 0
