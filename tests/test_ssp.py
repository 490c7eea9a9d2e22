"""The closed loop as an SSP package: structure, packaging, libcosim and fmpy's simulate_ssp.

The SSD binds a failed heater 15 on the plant and the full cascade with a
100 K/mm diagonal gain on the controller (``systems/ssp/SystemStructure.ssd``).
libcosim applies the bindings. fmpy's ``simulate_ssp`` starts every connector
at 0.0, so the estimator refuses its first step.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd

from orchestration.cosim.master import run_cosimulation
from orchestration.interop.build import build_all
from orchestration.interop.fmus import FMU_SOURCES, ensure_built
from orchestration.interop.ssp import (
    SSD_CONTROLLER_PARAMETERS,
    SSD_PLANT_PARAMETERS,
    SSD_SOURCE,
    SSP_NAME,
    closed_loop_connections,
    default_fmus,
    ensure_ssp,
    run_ssp,
    ssp_path,
)
from turbineshell.core import ShellParameters

#: Every test here builds the FMUs and packages them (libcosim, simulate_ssp).
pytestmark = pytest.mark.slow

DT_S = 60.0
N_STEPS = 18000  # 300 h
ZONE_15 = 14
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
TYPES = {"Real": float, "Integer": int, "Boolean": lambda v: {"true": True, "false": False}[v]}


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.fixture(scope="module")
def ssp(fmus):
    return ensure_ssp(fmus)


def _bindings(root) -> dict[str, dict]:
    out = {}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        values = {}
        for p in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                               "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
            (typed,) = list(p)
            values[p.get("name")] = TYPES[typed.tag.split("}")[1]](typed.get("value"))
        out[comp.get("name")] = values
    return out


def test_ssd_is_schema_valid_and_wires_the_loop_like_the_master(ssp):
    """fmpy reads the package with schema validation; connections, connectors and bindings check.

    Every connection names its startElement and endElement (libcosim needs
    both); each connector has the kind, type and SI unit of its FMU variable;
    the bindings set existing parameters of the right type to the documented values.
    """
    ssd = read_ssd(str(ssp), validate=True)
    elements = {e.name: e for e in ssd.system.elements}
    assert set(elements) == {"plant", "estimator", "controller"}
    fmus = default_fmus()
    assert {n: e.source for n, e in elements.items()} == {
        n: f"resources/{p.name}" for n, p in fmus.items()}
    got = [(c.startElement, c.startConnector, c.endElement, c.endConnector)
           for c in ssd.system.connections]
    assert got == [(c.start_element, c.start_connector, c.end_element, c.end_connector)
                   for c in closed_loop_connections()]

    with zipfile.ZipFile(ssp) as zf:
        text = zf.read("SystemStructure.ssd")
    assert text == SSD_SOURCE.read_bytes()
    root = ET.fromstring(text)
    for conn in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", NS):
        assert conn.get("startElement") and conn.get("endElement")
    md = {n: {v.name: v for v in read_model_description(str(p)).modelVariables}
          for n, p in fmus.items()}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        for conn in comp.iterfind("ssd:Connectors/ssd:Connector", NS):
            var = md[comp.get("name")][conn.get("name")]
            (typed,) = list(conn)
            assert conn.get("kind") == var.causality
            assert typed.tag.split("}")[1] == var.type
            assert typed.get("unit") == (var.unit if var.type == "Real" else None)
    bindings = _bindings(root)
    assert bindings == {"plant": SSD_PLANT_PARAMETERS, "controller": SSD_CONTROLLER_PARAMETERS,
                        "estimator": {}}
    for element, values in bindings.items():
        for name, value in values.items():
            var = md[element][name]
            assert var.causality == "parameter" and TYPES[var.type](
                str(value).lower() if isinstance(value, bool) else str(value)) == value


def test_ssp_packages_the_built_fmus_and_is_rebuilt_with_them(fmus, ssp, tmp_path, monkeypatch):
    """The .ssp holds the SSD and the FMUs byte for byte; an FMU newer than it rebuilds it.

    ``build_all`` (``./build_fmus.sh``) calls :func:`ensure_ssp`: checked in
    a scratch FMU folder (``TURBINESHELL_FMU_DIR``) holding current FMUs.
    """
    assert ssp == ssp_path() and ssp.name == SSP_NAME
    with zipfile.ZipFile(ssp) as zf:
        infos = {i.filename: i for i in zf.infolist()}
        assert set(infos) == {"SystemStructure.ssd"} | {f"resources/{p.name}"
                                                        for p in fmus.values()}
        for path in fmus.values():
            assert zf.read(f"resources/{path.name}") == path.read_bytes()
            assert infos[f"resources/{path.name}"].compress_type == zipfile.ZIP_STORED

    scratch = tmp_path / "fmus"
    scratch.mkdir()
    for path in fmus.values():
        shutil.copy2(path, scratch)
        shutil.copy2(path.with_name(path.name + ".sources.json"), scratch)
    monkeypatch.setenv("TURBINESHELL_FMU_DIR", str(scratch))
    built = build_all()  # current FMUs: nothing rebuilt, the .ssp written
    assert set(built) == set(FMU_SOURCES) and (scratch / SSP_NAME).is_file()
    first = (scratch / SSP_NAME).stat().st_mtime_ns
    assert ensure_ssp() == scratch / SSP_NAME
    assert (scratch / SSP_NAME).stat().st_mtime_ns == first  # up to date: not rewritten
    plant = scratch / fmus["plant"].name
    os.utime(plant, ns=(first + 10**9, first + 10**9))  # as if the plant had been rebuilt
    ensure_ssp()
    assert (scratch / SSP_NAME).stat().st_mtime_ns > first


def test_libcosim_runs_the_ssp_with_its_parameter_bindings(fmus, ssp):
    """from_ssp_file applies the bindings; 300 h equal the jacobi master given the same values.

    Read back after the run: heater_failed_15 true (14 false), mode 2,
    K_5_5 = 1e5 K/m (K_5_6 = 0). The failed heater gives no power though the
    controller commands it; the other heaters give their rated power when on. Heater
    inputs, commands and temperatures equal the fmpy jacobi master's exactly.
    """
    read_back = [("plant", "heater_failed_15"), ("plant", "heater_failed_14"),
                 ("controller", "mode"), ("controller", "K_5_5"), ("controller", "K_5_6")]
    lc = run_ssp(ssp, N_STEPS, dt_s=DT_S, read_back=read_back)
    assert [lc.values[k] for k in read_back] == [True, False, 2, 1e5, 0.0]
    assert lc.plant_input[:-1, ZONE_15].any()
    assert not lc.power_W[:, ZONE_15].any()
    others = np.arange(20) != ZONE_15
    rated_W = ShellParameters().heater_power_W
    np.testing.assert_array_equal(lc.power_W[1:, others], rated_W * lc.plant_input[:-1, others])

    ref = run_cosimulation(fmus, duration_s=N_STEPS * DT_S, dt_s=DT_S, record_every=1,
                           plant_parameters=SSD_PLANT_PARAMETERS,
                           controller_parameters=SSD_CONTROLLER_PARAMETERS, scheme="jacobi")
    np.testing.assert_array_equal(lc.plant_input[:-1], ref.heater_on[..., 0][:-1])
    np.testing.assert_array_equal(lc.heater_command[:-1], ref.heater_command[..., 0][:-1])
    np.testing.assert_array_equal(lc.shell_K, ref.shell_K[..., 0])
    np.testing.assert_array_equal(lc.power_W, ref.power_W[..., 0])


SIMULATE_SSP = textwrap.dedent("""
    import json, sys
    import fmpy.ssp.simulation as sim
    from fmpy.ssp.ssd import Parameter, ParameterSet

    steps, sets, made = [], [], []
    do_step, set_value, instantiate = sim.do_step, sim.set_value, sim.instantiate_fmu
    def record_instance(component, *args, **kwargs):
        made.append(component)
        return instantiate(component, *args, **kwargs)
    def record_step(component, time, step_size):
        steps.append([component.name, time])
        return do_step(component, time, step_size)
    def record_set(component, name, value):  # last field: set by a doStep (not instantiation)
        sets.append([component.name, name, value, bool(steps)])
        return set_value(component, name, value)
    sim.do_step, sim.set_value, sim.instantiate_fmu = record_step, record_set, record_instance

    def run(parameter_set):
        steps.clear(); sets.clear(); made.clear()
        try:
            sim.simulate_ssp(sys.argv[1], stop_time=3600.0, step_size=60.0,
                             parameter_set=parameter_set)
            error = None
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"
            for component in made:  # simulate_ssp leaves them allocated on failure
                sim.free_fmu(component)
        return {"error": error, "steps": list(steps), "sets": list(sets)}

    given = ParameterSet(name="ssd-values-and-valid-inputs")
    for name, value in json.loads(sys.argv[2]).items():
        given.parameters.append(Parameter(name=name, value=value))
    print(json.dumps([run(None), run(given)]))
    """)


def test_fmpy_simulate_ssp_fails_at_the_first_step(ssp, tmp_path):
    """simulate_ssp cannot run the loop: every connector starts at 0.0 K.

    Observed (fmpy 0.3.32, in a subprocess with its temp folder in tmp_path):
    the plant steps at t = 0, the estimator gets 0.0 on all its temperature
    inputs and discards; fmpy raises on the discard and stops. Without a
    parameter set no parameter is set (the SSD's bindings are ignored). With
    one (the SSD's values, plus valid temperatures for the estimator's and the
    controller's inputs) the parameters are set at instantiation, but every
    doStep first sets the inputs to the connectors' values, 0.0, so it fails
    the same way. A failed run leaves its FMU instances allocated (freed here:
    left alone, the interpreter sometimes aborts at exit, "corrupted
    double-linked list") and its extraction of the .ssp behind.
    """
    given = ({f"plant.{k}": v for k, v in SSD_PLANT_PARAMETERS.items()}
             | {f"controller.{k}": v for k, v in SSD_CONTROLLER_PARAMETERS.items()}
             | {f"estimator.T_upper_{j}": 600.0 for j in range(1, 11)}
             | {f"controller.T_zone_{z}": 600.0 for z in range(1, 21)})
    env = os.environ | {"TMPDIR": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", SIMULATE_SSP, str(ssp), json.dumps(given)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    plain, with_set = json.loads(proc.stdout.strip().splitlines()[-1])
    for run in (plain, with_set):
        assert run["error"] == "FMICallException: fmi2DoStep failed with status 2 (discard)."
        assert run["steps"] == [["plant", 0.0], ["estimator", 0.0]]
        stepped = [s for s in run["sets"] if s[0] == "estimator" and s[3]]
        assert len(stepped) == 20 and {s[2] for s in stepped} == {0.0}
    assert not [s for s in plain["sets"] if not s[3]]  # nothing set at instantiation
    applied = {(s[0], s[1]): s[2] for s in with_set["sets"] if not s[3]}
    assert applied[("estimator", "T_upper_1")] == 600.0
    assert applied[("plant", "heater_failed_15")] is True
    assert applied[("controller", "K_5_5")] == 1e5
    left = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert len(left) == 2 and all((p / "SystemStructure.ssd").is_file() for p in left)
