"""The closed loop's system files for other importers: the OSP-IS configuration and its
libcosim scenarios, and the SSP system structure, with the paths, element names and
connections they share.

- ``systems/osp/OspSystemStructure.xml``: the three FMUs wired as
  :mod:`orchestration.cosim.master` wires them, for libcosim; FMU sources relative to
  the file;
- ``systems/osp/scenarios/*.json``: libcosim scenarios (fault injection), checked by
  :func:`check_scenario`;
- ``systems/ssp/SystemStructure.ssd``: the same system as an SSP 1.0 system structure.

Both system files are generated (:func:`osp_text`, :func:`ssd_text`) from the FMUs'
model descriptions and the closed loop's links, as :mod:`turbineshell.fmu.interface`
declares them (:func:`~turbineshell.fmu.descriptions.model_description`,
:data:`~turbineshell.fmu.wiring.LINKS`), by
``python -m orchestration.interop.interface_tables`` (``--check`` to compare);
``tests/test_ports.py`` fails when a committed file differs.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestration.interop.fmus import FMU_SOURCES, REPO_ROOT, fmu_path
from turbineshell.core.units import COOLDOWN_S
from turbineshell.fmu import descriptions, interface, wiring
from turbineshell.fmu.interface import CONTROLLER, N_PER_HALF, PLANT, STATIONS

N = N_PER_HALF

SYSTEMS_DIR = REPO_ROOT / "systems"
OSP_CONFIG = SYSTEMS_DIR / "osp" / "OspSystemStructure.xml"
SCENARIO_DIR = SYSTEMS_DIR / "osp" / "scenarios"
STUCK_ON_7_SCENARIO = SCENARIO_DIR / "stuck_on_7_from_50h.json"
PAPER_CONTROLLER_SCENARIO = SCENARIO_DIR / "paper_controller.json"
#: Thermocouple faults as libcosim scenarios (written by ``python -m
#: orchestration.interop.ssp scenarios``): spec -> file.
SENSOR_SCENARIOS = {"tc_open:7@50h": SCENARIO_DIR / "tc_open_7_from_50h.json",
                    "tc_bias:15:-5@50h": SCENARIO_DIR / "tc_bias_15_-5K_from_50h.json"}
SSD_SOURCE = SYSTEMS_DIR / "ssp" / "SystemStructure.ssd"
SSP_NAME = "TurbineShellClosedLoop.ssp"

#: System element name -> FMU key of :data:`orchestration.interop.fmus.FMU_SOURCES`
#: (the element names are the master's FMU instance names).
ELEMENTS = {"plant": "plant", "estimator": "deflection", "controller": "controller"}

#: The parameters the SSD binds (systems/ssp/SystemStructure.ssd is generated with them).
SSD_PLANT_PARAMETERS = {PLANT["heater_failed"].name(15): True}
SSD_CONTROLLER_PARAMETERS = {"mode": 2} | {CONTROLLER["gain"].name((j, j)): 1e5 for j in STATIONS}

_OSP_NS = {"osp": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
_SSD_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
           "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
           "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


@dataclass(frozen=True)
class Connection:
    """One output -> input connection between two system elements."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    type: str = "Real"


def closed_loop_connections() -> tuple[Connection, ...]:
    """The declared wiring (:data:`turbineshell.fmu.wiring.LINKS`, which the master's
    :func:`orchestration.cosim.master._loop` exchanges), one entry per scalar."""
    return tuple(Connection(*c) for c in wiring.connections())


def default_fmus() -> dict[str, Path]:
    """Paths of the built FMUs by element name (see :data:`ELEMENTS`)."""
    return {element: fmu_path(key) for element, key in ELEMENTS.items()}


def by_element(fmus: dict[str, Path] | None) -> dict[str, Path]:
    """FMU paths by element name, from either keying (or the built FMUs for None).

    Accepts the element names of :data:`ELEMENTS` or the keys of
    :func:`orchestration.interop.fmus.ensure_built` (``plant``, ``deflection``, ``controller``).
    """
    if fmus is None:
        return default_fmus()
    if set(fmus) == set(FMU_SOURCES) and set(fmus) != set(ELEMENTS):
        return {element: Path(fmus[key]) for element, key in ELEMENTS.items()}
    return {element: Path(path) for element, path in fmus.items()}


# ---------------------------------------------------------------------- reading the sources
def osp_connections(path: Path = OSP_CONFIG) -> list[tuple[str, str, str, str]]:
    """``(simulator, variable, simulator, variable)`` of every VariableConnection, in order."""
    root = ET.parse(path).getroot()
    out = []
    for conn in root.iterfind("osp:Connections/osp:VariableConnection", _OSP_NS):
        a, b = conn.findall("osp:Variable", _OSP_NS)
        out.append((a.get("simulator"), a.get("name"), b.get("simulator"), b.get("name")))
    return out


def osp_sources(path: Path = OSP_CONFIG) -> dict[str, Path]:
    """FMU of each simulator of an OSP-IS configuration, resolved against the file's folder."""
    root = ET.parse(path).getroot()
    return {sim.get("name"): (Path(path).parent / sim.get("source")).resolve()
            for sim in root.iterfind("osp:Simulators/osp:Simulator", _OSP_NS)}


def ssd_sources(ssd: Path = SSD_SOURCE) -> dict[str, str]:
    """``source`` attribute of each SSD component (paths inside the .ssp)."""
    root = ET.parse(ssd).getroot()
    return {comp.get("name"): comp.get("source")
            for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", _SSD_NS)}



class LibcosimError(RuntimeError):
    """libcosim could not load, initialise or step the system.

    ``time_s`` is the simulation time libcosim had reached [s] (None before loading).
    """

    def __init__(self, message: str, time_s: float | None = None):
        super().__init__(message)
        self.time_s = time_s


def check_scenario(path: Path, variables: dict[str, Iterable[str]]) -> None:
    """Check that every event of a JSON scenario names an existing model and variable.

    libcosimpy 0.0.6 (libcosim 0.11) as a rule kills the whole process
    (SIGABRT, ``free(): invalid pointer``, or SIGSEGV) when a scenario names a
    variable the model does not have, instead of failing the load; an unknown
    model, action or a bad value is reported normally. ``variables`` maps each
    simulator name to its variable names.
    """
    try:
        scenario = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise LibcosimError(f"cannot read scenario {path}: {err}") from None
    defaults = scenario.get("defaults", {})
    for number, event in enumerate(scenario.get("events", []), start=1):
        model = event.get("model", defaults.get("model"))
        name = event.get("variable", defaults.get("variable"))
        if model in variables and name not in variables[model]:
            raise LibcosimError(f"scenario {path}, event {number}: simulator {model!r} has no "
                                f"variable {name!r}")


#: Controller parameters that put every test of the thermocouple check out of reach.
CHECK_OFF = {"reading_min_K": 0.0, "reading_max_K": 2000.0, "flatline_samples": 10_000_000}


def paper_controller_scenario(end_s: float = COOLDOWN_S) -> dict:
    """The libcosim scenario that turns the controller FMU's default (robust) parameters
    into the paper's controller at t = 0: an override of every tunable parameter whose
    value differs (``systems/osp/scenarios/paper_controller.json`` is this, written by
    ``python -m orchestration.interop.ssp scenarios``)."""
    from orchestration.case.study import controller_fmu_parameters
    from turbineshell.core.controller import controller_preset
    from turbineshell.fmu.interface import FIXED_DURING_RUN

    paper = controller_fmu_parameters(controller_preset("paper"))
    robust = controller_fmu_parameters(controller_preset("robust"))
    # what cannot change once the run has started stays as it is: the thermocouple check
    # (sensor_check, the observer's design) keeps running, with every test out of reach
    # (CHECK_OFF), so it flags nothing and replaces nothing: the paper's controller
    kept = {"sensor_check", *FIXED_DURING_RUN}
    events = [{"time": 0.0, "model": "controller", "variable": name, "action": "override",
               "value": paper[name]} for name in paper
              if paper[name] != robust[name] and name not in kept]
    events += [{"time": 0.0, "model": "controller", "variable": name, "action": "override",
                "value": value} for name, value in CHECK_OFF.items()]
    return {
        "description": "Selects the paper's controller (K = 50 I K/mm, 2 K band, no integral, "
                       "no accommodation, no isolation, no blanket cutout) from t = 0 by "
                       "overriding the controller FMU's tunable parameters that differ from "
                       "its robust defaults, and every test of the thermocouple check out of "
                       "reach (its observer, fixed at initialisation, keeps running and "
                       "flags nothing). Generated by python -m orchestration.interop.ssp "
                       "scenarios. Load it with any fault scenario; 'end' must not be "
                       "earlier than the end of the run.",
        "events": events,
        "end": end_s,
    }


def sensor_fault_scenario(spec: str, end_s: float = COOLDOWN_S) -> dict:
    """A thermocouple fault (``tc_open`` or ``tc_bias``) as a libcosim scenario: what the
    fmpy master does between the plant and its readers, as variable modifiers on the
    readers' inputs (an ``override`` to the open reading, a ``bias``) from the onset.

    ``tc_stuck`` and ``tc_drift`` have no libcosim action (a value frozen at a time the
    scenario cannot read, a ramp) and are refused with a LibcosimError."""
    from turbineshell.core.sensors import TC_OFFSET, TC_OPEN, TC_OPEN_READING_K
    from turbineshell.faults import parse_fault

    fault = parse_fault(spec)
    events = []
    for ov in fault.overrides():
        if ov.mode == TC_OPEN:
            action, value = "override", TC_OPEN_READING_K
        elif ov.mode == TC_OFFSET and ov.drift_K_per_s == 0.0:
            action, value = "bias", ov.bias_K
        else:
            raise LibcosimError(f"{spec}: a libcosim scenario can override or bias an input, "
                                "not freeze or ramp it; use the fmpy master")
        # every input the plant's thermocouple output feeds reads the faulty value
        for model, variable in wiring.readers("plant", PLANT["T_zone"].name(ov.zone)):
            events.append({"time": ov.onset_s, "model": model, "variable": variable,
                           "action": action, "value": value})
    return {
        "description": f"Thermocouple fault {fault.spec}, as the fmpy master injects it: what "
                       "the estimator and the controller read of the plant's zone "
                       "temperature, modified from the onset (the plant is not changed). "
                       "Generated by python -m orchestration.interop.ssp scenarios. 'end' "
                       "must not be earlier than the end of the run.",
        "events": events,
        "end": end_s,
    }



# ---------------------------------------------------------------------- generated sources
_OSP_HEADER = """\
<?xml version="1.0" encoding="utf-8"?>
<!--
  turbineshell closed loop for libcosim (OSP-IS system structure).

  Generated from the declared wiring (turbineshell.fmu.wiring.LINKS, which
  orchestration/cosim/master.py exchanges) by
  python -m orchestration.interop.interface_tables: do not edit. Every
  connection is output (first Variable) -> input (second Variable). Sources
  are relative to this file: build them with ./build_fmus.sh first.
  Base step 60 s (OSP-IS times are in seconds; libcosimpy's API uses ns).
  libcosim's fixedStep algorithm is Jacobi: every FMU steps from t_k with the
  outputs of the other FMUs after step k-1; orchestration.cosim.master's
  scheme="jacobi" reproduces it. libcosim initialises the loop only because
  the plant reports its initial state in Initialization Mode. See
  systems/README.md; run with orchestration.interop.ssp.run_osp or
  python -m orchestration.interop.ssp compare osp.
-->
"""
_SSD_HEADER = """\
<?xml version="1.0" encoding="UTF-8"?>
<!--
  turbineshell closed loop as an SSP 1.0 system structure (source of
  TurbineShellClosedLoop.ssp; orchestration/interop/ssp.py packages it with the three
  FMUs under resources/, ./build_fmus.sh writes build/fmus/TurbineShellClosedLoop.ssp).

  Generated from the declared ports and wiring (turbineshell.fmu.interface, which
  orchestration/cosim/master.py exchanges) and SSD_PLANT_PARAMETERS /
  SSD_CONTROLLER_PARAMETERS of orchestration/interop/ssp.py by
  python -m orchestration.interop.interface_tables: do not edit. Every Connection
  names its startElement and endElement (libcosim requires both).

  Case bound by the ParameterBindings (inline ParameterValues, applied by
  libcosim before initialisation; fmpy's simulate_ssp ignores them):
    plant      heater_failed_15 = true   heater of lower zone 15 (under upper
               zone 5) failed open, the paper's Table 1 "one failed heater" case;
    controller mode = 2 (full cascade) and the outer-loop gain K = 100 K/mm
               (1e5 K/m) on the diagonal, twice the paper's 50 K/mm (the
               other entries keep their default 0).
  SI units throughout (K, W, m); the DefaultExperiment is the 300 h cooldown
  at the 60 s base step (libcosim's fixed-step algorithm, OSP annotation).

  libcosim (CosimExecution.from_ssp_file) runs it (it needs the plant's
  initial state in Initialization Mode, which the plant reports); fmpy's
  simulate_ssp cannot (every connector starts at 0.0, which the estimator
  refuses). See systems/README.md.
-->
"""
#: What the SSD says of each component, and the names of its bound parameter sets.
_SSD_COMPONENTS = {
    "plant": ("shell halves, heating blankets, rotor (fmus/plant)", "failed-heater-15"),
    "estimator": ("stringed-beam deflection estimate from the 20 thermocouples "
                  "(fmus/deflection)", None),
    "controller": ("cascaded relay controller (fmus/controller)", "full-cascade-100-K-per-mm"),
}
_SSD_SYSTEM = ("Fault-tolerant thermal control of steam-turbine shell deflections: plant, "
               "deflection estimator and cascaded controller")
BASE_STEP_S, STOP_TIME_S = 60.0, COOLDOWN_S


def _model_name(element: str) -> str:
    return descriptions.model_description(element).modelName


def osp_text() -> str:
    """``systems/osp/OspSystemStructure.xml`` as the declared wiring generates it."""
    lines = [f'<OspSystemStructure xmlns="{_OSP_NS["osp"]}" version="0.1">',
             "    <StartTime>0.0</StartTime>",
             f"    <BaseStepSize>{BASE_STEP_S!r}</BaseStepSize>",
             "    <Algorithm>fixedStep</Algorithm>", "    <Simulators>"]
    lines += [f'        <Simulator name="{element}" source="../../build/fmus/'
              f'{_model_name(element)}.fmu" stepSize="{BASE_STEP_S!r}"/>' for element in ELEMENTS]
    lines += ["    </Simulators>", "    <Connections>"]
    for link in wiring.LINKS:
        kind = f" ({link.type})" if link.type != "Real" else ""
        lines.append(f"        <!-- {link.start} -> {link.end}{kind}: {link.note} -->")
        for a, b in link.pairs():
            lines += ["        <VariableConnection>",
                      f'            <Variable simulator="{link.start}" name="{a}"/>',
                      f'            <Variable simulator="{link.end}" name="{b}"/>',
                      "        </VariableConnection>"]
    lines += ["    </Connections>", "</OspSystemStructure>"]
    return _OSP_HEADER + "\n".join(lines) + "\n"


def _ssv_value(var, value) -> str:
    """An SSV value element for ``value`` of the model variable ``var`` (its unit)."""
    if isinstance(value, bool | np.bool_):
        return f'<ssv:Boolean value="{str(bool(value)).lower()}"/>'
    if isinstance(value, int | np.integer):
        return f'<ssv:Integer value="{int(value)}"/>'
    unit = f' unit="{var.unit}"' if var.unit else ""
    return f'<ssv:Real value="{float(value)!r}"{unit}/>'


def ssd_text() -> str:
    """``systems/ssp/SystemStructure.ssd`` as the model descriptions
    (:func:`turbineshell.fmu.descriptions.model_description`), the declared wiring and the
    bound parameters (:data:`SSD_PLANT_PARAMETERS`, :data:`SSD_CONTROLLER_PARAMETERS`)
    generate it: each component's connectors are its connected inputs and outputs, in
    value-reference order."""
    connected = {(s, a) for s, a, _, _, _ in wiring.connections()}
    connected |= {(e, b) for _, _, e, b, _ in wiring.connections()}
    bindings = {"plant": SSD_PLANT_PARAMETERS, "estimator": {},
                "controller": SSD_CONTROLLER_PARAMETERS}
    units: list[str] = []
    lines = ["<ssd:SystemStructureDescription"]
    lines += [f'    xmlns:{k}="{_SSD_NS[k]}"' for k in ("ssc", "ssd", "ssv")]
    lines += ['    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"',
              '    version="1.0" name="TurbineShellClosedLoop">',
              f'  <ssd:System name="TurbineShellClosedLoop" description="{_SSD_SYSTEM}">',
              "    <ssd:Elements>"]
    for element in interface.ELEMENTS:
        md = descriptions.model_description(element)
        comment, set_name = _SSD_COMPONENTS[element]
        lines += [f"      <!-- {comment} -->",
                  f'      <ssd:Component name="{element}" source="resources/'
                  f'{md.modelName}.fmu" type="application/x-fmu-sharedlibrary">',
                  "        <ssd:Connectors>"]
        for v in md.modelVariables:
            if v.causality not in ("input", "output") or (element, v.name) not in connected:
                continue
            if v.type == "Real":
                units += [v.unit] if v.unit and v.unit not in units else []
                kind = f'<ssc:Real unit="{v.unit}"/>' if v.unit else "<ssc:Real/>"
            else:
                kind = f"<ssc:{v.type}/>"
            lines.append(f'          <ssd:Connector name="{v.name}" '
                         f'kind="{v.causality}">{kind}</ssd:Connector>')
        lines.append("        </ssd:Connectors>")
        if bindings[element]:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>",
                      "            <ssd:ParameterValues>",
                      f'              <ssv:ParameterSet version="1.0" name="{set_name}">',
                      "                <ssv:Parameters>"]
            for name, value in bindings[element].items():
                var = descriptions.variable(element, name)
                if var.unit and not isinstance(value, bool | int) and var.unit not in units:
                    units.append(var.unit)
                lines.append(f'                  <ssv:Parameter name="{name}">'
                             f"{_ssv_value(var, value)}</ssv:Parameter>")
            lines += ["                </ssv:Parameters>", "              </ssv:ParameterSet>",
                      "            </ssd:ParameterValues>", "          </ssd:ParameterBinding>",
                      "        </ssd:ParameterBindings>"]
        lines.append("      </ssd:Component>")
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    lines += [f'      <ssd:Connection startElement="{s}" startConnector="{a}" endElement="{e}" '
              f'endConnector="{b}"/>' for s, a, e, b, _ in wiring.connections()]
    lines += ["    </ssd:Connections>", "  </ssd:System>", "  <ssd:Units>"]
    definitions = {u.name: u for element in interface.ELEMENTS
                   for u in descriptions.model_description(element).unitDefinitions}
    for unit in units:
        base = definitions[unit].baseUnit
        exponents = " ".join(f'{k}="{getattr(base, k)}"' for k in interface.BASE_UNITS
                             if getattr(base, k))
        lines.append(f'    <ssc:Unit name="{unit}"><ssc:BaseUnit {exponents}/></ssc:Unit>')
    lines += ["  </ssd:Units>",
              f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{STOP_TIME_S!r}">',
              "    <ssd:Annotations>",
              '      <ssc:Annotation type="com.opensimulationplatform">',
              "        <osp:Algorithm>",
              f'          <osp:FixedStepAlgorithm baseStepSize="{BASE_STEP_S!r}"/>',
              "        </osp:Algorithm>", "      </ssc:Annotation>", "    </ssd:Annotations>",
              "  </ssd:DefaultExperiment>", "</ssd:SystemStructureDescription>"]
    return _SSD_HEADER + "\n".join(lines) + "\n"


def generated_systems() -> dict[Path, str]:
    """The system files generated from the declaration, by path."""
    return {OSP_CONFIG: osp_text(), SSD_SOURCE: ssd_text()}


