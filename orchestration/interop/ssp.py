"""The closed loop as an SSP package and as an OSP-IS configuration, and running both in libcosim.

Sources, in the repository:

- ``systems/osp/OspSystemStructure.xml``: the three FMUs wired as
  :mod:`orchestration.cosim.master` wires them, for libcosim
  (``CosimExecution.from_osp_config_file``); FMU sources relative to the file;
- ``systems/osp/scenarios/*.json``: libcosim scenarios (fault injection);
- ``systems/ssp/SystemStructure.ssd``: the same system as an SSP 1.0 system
  structure, with inline ParameterBindings (see the file's header comment).

Both system files are generated (:func:`osp_text`, :func:`ssd_text`) from the
declaration of the FMUs' ports and of the closed loop's links,
:mod:`turbineshell.fmu.interface`, by ``python -m orchestration.interop.interface_tables``
(``--check`` to compare); ``tests/test_ports.py`` fails when a committed file differs.

:func:`build_ssp` packages the SSD and the three built FMUs (``resources/*.fmu``)
into ``TurbineShellClosedLoop.ssp``; :func:`ensure_ssp` does so when the
package is missing or older than the SSD or an FMU, and is called at the end of
:func:`orchestration.interop.fmus.ensure_built`, so ``./build_fmus.sh`` writes
``build/fmus/TurbineShellClosedLoop.ssp``.

:func:`run_osp` and :func:`run_ssp` run the system in libcosim (libcosimpy)
and return the plant's shell temperatures, the plant's heater inputs and the
controller's relay commands at every step, as :class:`LibcosimResult`, laid out
like the master's one-run :class:`~turbineshell.core.closed_loop.Trajectory`, so the
two compare row by row.
libcosim's fixed-step algorithm is Jacobi; ``run_cosimulation(...,
scheme="jacobi")`` reproduces it (``systems/README.md``).

Command line::

    python -m orchestration.interop.ssp build            # write the .ssp next to the FMUs
    python -m orchestration.interop.ssp compare osp   # 300 h, stuck_on:7@50h, libcosim vs masters
    python -m orchestration.interop.ssp compare osp --controller paper   # the paper's controller
    python -m orchestration.interop.ssp scenarios     # systems/osp/scenarios/paper_controller.json
    python -m orchestration.interop.ssp compare ssp      # 300 h, the SSD's parameters
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestration.interop.fmus import FMU_SOURCES, REPO_ROOT, fmu_dir, fmu_path
from turbineshell.core.validation import steps_of
from turbineshell.files import replaced_atomically
from turbineshell.fmu import interface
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
    """The declared wiring (:data:`turbineshell.fmu.interface.LINKS`, which the master's
    :func:`orchestration.cosim.master._loop` exchanges), one entry per scalar."""
    return tuple(Connection(*c) for c in interface.connections())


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


# ---------------------------------------------------------------------- SSP packaging
def build_ssp(out_path: Path, fmus: dict[str, Path] | None = None,
              ssd: Path = SSD_SOURCE) -> Path:
    """Package ``ssd`` and the three FMUs into the SSP archive ``out_path``.

    Parameters
    ----------
    out_path : Path
        The ``.ssp`` to write (replaced atomically).
    fmus : dict, optional
        FMU paths (see :func:`by_element`; default the built FMUs).
    ssd : Path
        The system structure, stored as ``SystemStructure.ssd``; each component's
        ``source`` must be ``resources/<FMU file name>``.

    Returns
    -------
    Path
        ``out_path``.
    """
    fmus = by_element(fmus)
    sources = ssd_sources(ssd)
    if set(sources) != set(fmus):
        raise ValueError(f"{ssd} has components {sorted(sources)}, FMUs given for {sorted(fmus)}")
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with replaced_atomically(out_path) as tmp, zipfile.ZipFile(tmp, "w") as zf:
        zf.write(ssd, "SystemStructure.ssd", compress_type=zipfile.ZIP_DEFLATED)
        for element, source in sources.items():
            fmu = Path(fmus[element])
            if source != f"resources/{fmu.name}":
                raise ValueError(f"{ssd}: component {element!r} has source {source!r}, "
                                 f"expected 'resources/{fmu.name}'")
            if not fmu.is_file():
                raise FileNotFoundError(f"FMU {fmu} is missing: run ./build_fmus.sh")
            zf.write(fmu, source, compress_type=zipfile.ZIP_STORED)  # an FMU is a zip already
    return out_path


def ssp_path() -> Path:
    """Where :func:`ensure_ssp` writes the package (next to the built FMUs)."""
    return fmu_dir() / SSP_NAME


def ensure_ssp(fmus: dict[str, Path] | None = None, log=None) -> Path | None:
    """Rebuild the .ssp if it is missing or older than the SSD or one of the FMUs.

    Returns the package path, or None without a source checkout (no SSD).
    """
    if not SSD_SOURCE.is_file():
        return None
    fmus = by_element(fmus)
    out = ssp_path()
    inputs = [SSD_SOURCE, *fmus.values()]
    if out.is_file() and out.stat().st_mtime_ns >= max(p.stat().st_mtime_ns for p in inputs):
        return out
    if log:
        log(f"packaging {out.name} from {SSD_SOURCE.relative_to(REPO_ROOT)} and the FMUs ...")
    return build_ssp(out, fmus)


# ---------------------------------------------------------------------- libcosim
class LibcosimError(RuntimeError):
    """libcosim could not load, initialise or step the system.

    ``time_s`` is the simulation time libcosim had reached [s] (None before loading).
    """

    def __init__(self, message: str, time_s: float | None = None):
        super().__init__(message)
        self.time_s = time_s


@dataclass
class LibcosimResult:
    """One libcosim run, row ``k`` at ``t_k`` (the rows of the master's one-run
    :class:`~turbineshell.core.closed_loop.Trajectory`).

    ``plant_input[k]`` is the plant's heater input held over the step from
    ``t_k``, ``heater_command[k]`` the command the controller returned from the
    step from ``t_k`` (in libcosim's Jacobi exchange, the plant's input of step
    ``k + 1``); their last rows repeat the one before. ``shell_K`` holds the 24
    shell nodes (upper 0..11, then lower 0..11) [K], ``power_W[k]`` the heater
    power over the step ending at ``t_k`` [W].
    """

    time_s: np.ndarray
    shell_K: np.ndarray
    power_W: np.ndarray
    plant_input: np.ndarray
    heater_command: np.ndarray
    values: dict = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def zone_K(self) -> np.ndarray:
        """Zone (thermocouple) temperatures, zones 1..20 [K]."""
        nn = N + 2
        return np.hstack([self.shell_K[:, 1:nn - 1], self.shell_K[:, nn + 1:2 * nn - 1]])

    def deflection_m(self, parameters=None) -> np.ndarray:
        """True deflection at the 10 stations and mid-span from the plant's nodes [m]."""
        from turbineshell.core import DeflectionModel, ShellParameters

        nn = N + 2
        model = DeflectionModel(parameters or ShellParameters())
        return (model.node_map @ (self.shell_K[:, :nn] - self.shell_K[:, nn:]).T).T


def _libcosim():
    """Import libcosimpy lazily (an optional dependency: the test extra)."""
    from libcosimpy import CosimEnums, CosimExecution, CosimManipulator, CosimObserver, _internal

    return CosimExecution, CosimManipulator, CosimObserver, _internal, CosimEnums


def osp_config_for(fmus: dict[str, Path] | None, config: Path = OSP_CONFIG,
                   out_dir: Path | None = None) -> Path:
    """The OSP-IS configuration to load for ``fmus``.

    The shipped file when its relative sources already point at ``fmus``;
    otherwise (e.g. ``TURBINESHELL_FMU_DIR`` set) a copy in ``out_dir`` with
    the sources replaced by the given absolute paths.
    """
    fmus = by_element(fmus)
    current = osp_sources(config)
    if all(current[name] == Path(path).resolve() for name, path in fmus.items()):
        return config
    tree = ET.parse(config)
    for sim in tree.getroot().iterfind("osp:Simulators/osp:Simulator", _OSP_NS):
        sim.set("source", str(Path(fmus[sim.get("name")]).resolve()))
    ET.register_namespace("", _OSP_NS["osp"])
    out_dir = Path(tempfile.mkdtemp(prefix="osp_") if out_dir is None else out_dir)
    out = out_dir / config.name
    tree.write(out, encoding="utf-8", xml_declaration=True)
    return out


def run_osp(n_steps: int, *, scenarios: Sequence[Path] = (), fmus: dict[str, Path] | None = None,
            config: Path = OSP_CONFIG, read_back: Iterable[tuple[str, str]] = (),
            dt_s: float = 60.0) -> LibcosimResult:
    """Run the OSP-IS configuration in libcosim for ``n_steps`` base steps.

    Parameters
    ----------
    n_steps : int
        Number of communication steps (the configuration's base step, 60 s).
    scenarios : sequence of Path
        libcosim scenario files, each loaded into its own scenario manager
        before the first step (their times are relative to t = 0) [s].
    fmus : dict, optional
        FMU paths (see :func:`by_element`); default the built ones, with which the
        shipped configuration is loaded as it is.
    config : Path
        The OSP-IS configuration.
    read_back : iterable of (element, variable)
        Variables whose last values are returned in :attr:`LibcosimResult.values`.
    dt_s : float
        The configuration's base step, to check the time reached [s].
    """
    CosimExecution = _libcosim()[0].CosimExecution
    with tempfile.TemporaryDirectory(prefix="libcosim_run_") as tmp:
        path = osp_config_for(fmus, config, Path(tmp))

        def create():
            try:
                return CosimExecution.from_osp_config_file(str(path))
            except AssertionError as err:  # libcosimpy asserts on a NULL execution
                raise LibcosimError(f"libcosim could not load {path}: {err}") from None

        return _run(create, n_steps, dt_s, scenarios, read_back, Path(tmp))


def run_ssp(ssp: Path, n_steps: int, *, dt_s: float = 60.0, scenarios: Sequence[Path] = (),
            read_back: Iterable[tuple[str, str]] = ()) -> LibcosimResult:
    """Run an SSP package in libcosim (``from_ssp_file``, fixed step ``dt_s`` [s]).

    Other parameters as :func:`run_osp`.
    """
    CosimExecution = _libcosim()[0].CosimExecution

    def create():
        try:
            return CosimExecution.from_ssp_file(str(ssp), int(round(dt_s * 1e9)))
        except AssertionError as err:
            raise LibcosimError(f"libcosim could not load {ssp}: {err}") from None

    with tempfile.TemporaryDirectory(prefix="libcosim_run_") as tmp:
        return _run(create, n_steps, dt_s, scenarios, read_back, Path(tmp))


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


def paper_controller_scenario(end_s: float = 1080000.0) -> dict:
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


def sensor_fault_scenario(spec: str, end_s: float = 1080000.0) -> dict:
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
        for model, variable in interface.readers("plant", PLANT["T_zone"].name(ov.zone)):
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


def _log_config(path: Path) -> Path:
    """A file-observer configuration: the heater commands at the plant and the controller."""
    def names(ports):
        return "".join(f'    <variable name="{n}"/>\n' for n in ports["heater_cmd"].names())

    path.write_text('<simulators timeStampedFileNames="false">\n' + "".join(
        f'  <simulator name="{sim}" decimationFactor="1">\n{names(ports)}  </simulator>\n'
        for sim, ports in (("plant", PLANT), ("controller", CONTROLLER))) + "</simulators>\n")
    return path


def quiet_libcosim() -> None:
    """Set libcosim's (process-wide) log level to warning.

    libcosimpy 0.0.6 logs at debug level by default, several lines per FMI
    call; the FMUs' own messages (error level) still reach stderr.
    """
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)


def _run(create, n_steps, dt_s, scenarios, read_back, tmp: Path) -> LibcosimResult:
    _, CosimManipulator, CosimObserver, internal, enums = _libcosim()
    CosimVariableType = enums.CosimVariableType
    lib = internal.libcosimc()
    quiet_libcosim()
    execution = create()
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    missing = set(ELEMENTS) - set(index)
    if missing:
        raise LibcosimError(f"the system has no simulator(s) {sorted(missing)}")
    variables = {name: {v.name.decode(): v for v in execution.slave_variables(i)}
                 for name, i in index.items()}

    managers = []
    for scenario in scenarios:
        check_scenario(scenario, variables)
        manager = CosimManipulator.CosimManipulator.create_scenario_manager()
        execution.add_manipulator(manager)
        if not execution.load_scenario(manager, str(scenario)):
            raise LibcosimError(f"libcosim refused scenario {scenario}: "
                                f"{internal.get_last_error_message()}")
        managers.append(manager)

    # Reals through a time-series observer (full double precision, all steps);
    # Booleans have no time-series support: a file observer writes them per step.
    # (the unbuffered one keeps only the last 10 000 samples in libcosimc 0.11)
    series = CosimObserver.CosimObserver.create_time_series(buffer_size=n_steps + 1)
    execution.add_observer(series)
    nodes = PLANT["T_upper"].names() + PLANT["T_lower"].names()
    powers = PLANT["P_heater"].names()
    for name in nodes + powers:
        if not series.start_time_series(index["plant"], variables["plant"][name].reference,
                                        CosimVariableType.REAL):
            raise LibcosimError(f"cannot observe plant {name}")
    create_file_observer = internal.wrap_function(
        lib, "cosim_file_observer_create_from_cfg", argtypes=[ctypes.c_char_p, ctypes.c_char_p],
        restype=ctypes.POINTER(CosimObserver.CosimObserver))
    log_dir = tmp / "log"
    pointer = create_file_observer(str(log_dir).encode(), str(_log_config(tmp / "LogConfig.xml"))
                                   .encode())
    if not pointer:
        raise LibcosimError(f"cannot create the file observer: {internal.get_last_error_message()}")
    # libcosimpy 0.0.6 leaves its from_cfg constructor commented out; wrap the pointer the
    # same way its own classmethods do
    files = CosimObserver.CosimObserver(CosimObserver.CosimObserver._CosimObserver__create_key,
                                        pointer)
    execution.add_observer(files)
    last = CosimObserver.CosimObserver.create_last_value()
    execution.add_observer(last)

    start = time.perf_counter()
    ok = execution.step(n_steps)
    wall = time.perf_counter() - start
    reached_s = execution.status().current_time * 1e-9
    if not ok:
        message = internal.get_last_error_message()
        del execution, files, series, last, managers
        gc.collect()
        raise LibcosimError(f"libcosim step failed at t = {reached_s / 3600:.3f} h: "
                            f"{message.strip()}", reached_s)
    if abs(reached_s - n_steps * dt_s) > 1e-6:
        raise LibcosimError(f"libcosim reached {reached_s} s, expected {n_steps * dt_s} s")

    shell, power = (np.column_stack([
        _real_samples(lib, series, index["plant"], variables["plant"][name].reference, n_steps + 1)
        for name in names]) for names in (nodes, powers))
    values = {}
    for element, name in read_back:
        var = variables[element][name]
        getter = {0: last.last_real_values, 1: last.last_integer_values,
                  3: last.last_boolean_values}[var.type]
        values[(element, name)] = getter(index[element], [var.reference])[0]
    # the file observer's CSV is complete only once libcosim releases it
    del execution, files, series, last, managers
    gc.collect()
    plant_rows = _read_log(log_dir, "plant", n_steps)
    controller_rows = _read_log(log_dir, "controller", n_steps)
    # row n of the log holds what the FMU held after step n-1: the plant's input over
    # step n-1 and the command the controller returned from step n-1
    plant_input = np.vstack([plant_rows[1:], plant_rows[-1:]])
    command = np.vstack([controller_rows[1:], controller_rows[-1:]])
    return LibcosimResult(time_s=np.arange(n_steps + 1) * dt_s, shell_K=shell, power_W=power,
                          plant_input=plant_input, heater_command=command, values=values,
                          wall_s=wall)


def _real_samples(lib, observer, slave: int, reference: int, count: int) -> np.ndarray:
    """All ``count`` samples of one observed Real from step 0.

    Called directly: libcosimpy's ``time_series_real_samples`` trims its result
    by the number of zero step numbers, which drops the last sample whenever
    step 0 is among those read.
    """
    fn = lib.cosim_observer_slave_get_real_samples
    fn.restype = ctypes.c_int64
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64,
                   ctypes.c_size_t, ctypes.POINTER(ctypes.c_double),
                   ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_int64)]
    values = np.zeros(count)
    steps = np.zeros(count, dtype=np.int64)
    times = np.zeros(count, dtype=np.int64)
    got = fn(ctypes.cast(observer.ptr(), ctypes.c_void_p), slave, reference, 0, count,
             values.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
             steps.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
             times.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)))
    if got != count or not np.array_equal(steps, np.arange(count)):
        raise LibcosimError(f"time series of variable {reference}: {got} of {count} samples")
    return values


def _read_log(log_dir: Path, simulator: str, n_steps: int) -> np.ndarray:
    files = sorted(log_dir.glob(f"{simulator}*.csv"))
    if len(files) != 1:
        raise LibcosimError(f"expected one file-observer log of {simulator}, found {files}")
    data = np.loadtxt(files[0], delimiter=",", skiprows=1, ndmin=2)
    if data.shape != (n_steps + 1, 2 + 2 * N) or not np.array_equal(data[:, 1],
                                                                     np.arange(n_steps + 1)):
        raise LibcosimError(f"{files[0].name}: unexpected shape {data.shape} or step numbers")
    return data[:, 2:] != 0


def plant_initial_outputs(plant_fmu: Path | None = None) -> np.ndarray:
    """Zone temperatures the plant FMU reports in Initialization Mode [K].

    libcosim propagates outputs between FMUs while they are all in
    Initialization Mode (before ``fmi2ExitInitializationMode``), so the
    estimator and the controller leave initialisation with these values as
    their temperature inputs.
    """
    from orchestration.cosim.fmi import FmuInstance

    names = PLANT["T_zone"].names()
    with FmuInstance(plant_fmu or fmu_path("plant"), "plant-initialisation-probe") as inst:
        fmu = inst.fmu
        inst.call("fmi2SetupExperiment", fmu.fmi2SetupExperiment, fmu.component,
                  0, 0.0, 0.0, 0, 0.0)
        inst.call("fmi2EnterInitializationMode", fmu.fmi2EnterInitializationMode,
                  fmu.component)
        values = inst.get_values(names)
    return np.array([values[n] for n in names])


# ---------------------------------------------------------------------- generated sources
_OSP_HEADER = """\
<?xml version="1.0" encoding="utf-8"?>
<!--
  turbineshell closed loop for libcosim (OSP-IS system structure).

  Generated from the declared wiring (turbineshell.fmu.interface.LINKS, which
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
BASE_STEP_S, STOP_TIME_S = 60.0, 1080000.0


def _model_name(element: str) -> str:
    return FMU_SOURCES[ELEMENTS[element]][1]


def osp_text() -> str:
    """``systems/osp/OspSystemStructure.xml`` as the declared wiring generates it."""
    lines = [f'<OspSystemStructure xmlns="{_OSP_NS["osp"]}" version="0.1">',
             "    <StartTime>0.0</StartTime>",
             f"    <BaseStepSize>{BASE_STEP_S!r}</BaseStepSize>",
             "    <Algorithm>fixedStep</Algorithm>", "    <Simulators>"]
    lines += [f'        <Simulator name="{element}" source="../../build/fmus/'
              f'{_model_name(element)}.fmu" stepSize="{BASE_STEP_S!r}"/>' for element in ELEMENTS]
    lines += ["    </Simulators>", "    <Connections>"]
    for link in interface.LINKS:
        kind = f" ({link.type})" if link.type != "Real" else ""
        lines.append(f"        <!-- {link.start} -> {link.end}{kind}: {link.note} -->")
        for a, b in link.pairs():
            lines += ["        <VariableConnection>",
                      f'            <Variable simulator="{link.start}" name="{a}"/>',
                      f'            <Variable simulator="{link.end}" name="{b}"/>',
                      "        </VariableConnection>"]
    lines += ["    </Connections>", "</OspSystemStructure>"]
    return _OSP_HEADER + "\n".join(lines) + "\n"


def _ssv_value(group, value) -> str:
    if isinstance(value, bool | np.bool_):
        return f'<ssv:Boolean value="{str(bool(value)).lower()}"/>'
    if isinstance(value, int | np.integer):
        return f'<ssv:Integer value="{int(value)}"/>'
    unit = f' unit="{group.si_unit}"' if group is not None and group.si_unit else ""
    return f'<ssv:Real value="{float(value)!r}"{unit}/>'


def ssd_text() -> str:
    """``systems/ssp/SystemStructure.ssd`` as the declared ports, wiring and the bound
    parameters (:data:`SSD_PLANT_PARAMETERS`, :data:`SSD_CONTROLLER_PARAMETERS`)
    generate it: each component's connectors are its connected ports, in the
    declaration's order."""
    connected = {(s, a) for s, a, _, _, _ in interface.connections()}
    connected |= {(e, b) for _, _, e, b, _ in interface.connections()}
    bindings = {"plant": SSD_PLANT_PARAMETERS, "estimator": {},
                "controller": SSD_CONTROLLER_PARAMETERS}
    units: list[str] = []
    lines = ["<ssd:SystemStructureDescription"]
    lines += [f'    xmlns:{k}="{_SSD_NS[k]}"' for k in ("ssc", "ssd", "ssv")]
    lines += ['    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"',
              '    version="1.0" name="TurbineShellClosedLoop">',
              f'  <ssd:System name="TurbineShellClosedLoop" description="{_SSD_SYSTEM}">',
              "    <ssd:Elements>"]
    for element, ports in interface.ELEMENTS.items():
        comment, set_name = _SSD_COMPONENTS[element]
        lines += [f"      <!-- {comment} -->",
                  f'      <ssd:Component name="{element}" source="resources/'
                  f'{_model_name(element)}.fmu" type="application/x-fmu-sharedlibrary">',
                  "        <ssd:Connectors>"]
        for group in ports:
            if group.causality not in ("input", "output"):
                continue
            for name in group.names():
                if (element, name) not in connected:
                    continue
                if group.type == "Real":
                    unit = group.si_unit
                    units += [unit] if unit and unit not in units else []
                    kind = f'<ssc:Real unit="{unit}"/>' if unit else "<ssc:Real/>"
                else:
                    kind = f"<ssc:{group.type}/>"
                lines.append(f'          <ssd:Connector name="{name}" '
                             f'kind="{group.causality}">{kind}</ssd:Connector>')
        lines.append("        </ssd:Connectors>")
        if bindings[element]:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>",
                      "            <ssd:ParameterValues>",
                      f'              <ssv:ParameterSet version="1.0" name="{set_name}">',
                      "                <ssv:Parameters>"]
            for name, value in bindings[element].items():
                group = ports.lookup(name)
                unit = group.si_unit if group is not None else None
                if unit and not isinstance(value, bool | int) and unit not in units:
                    units.append(unit)
                lines.append(f'                  <ssv:Parameter name="{name}">'
                             f"{_ssv_value(group, value)}</ssv:Parameter>")
            lines += ["                </ssv:Parameters>", "              </ssv:ParameterSet>",
                      "            </ssd:ParameterValues>", "          </ssd:ParameterBinding>",
                      "        </ssd:ParameterBindings>"]
        lines.append("      </ssd:Component>")
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    lines += [f'      <ssd:Connection startElement="{s}" startConnector="{a}" endElement="{e}" '
              f'endConnector="{b}"/>' for s, a, e, b, _ in interface.connections()]
    lines += ["    </ssd:Connections>", "  </ssd:System>", "  <ssd:Units>"]
    from turbineshell.fmu.build import KNOWN_UNITS

    for unit in units:
        base = " ".join(f'{k}="{v}"' for k, v in KNOWN_UNITS[unit][0].items())
        lines.append(f'    <ssc:Unit name="{unit}"><ssc:BaseUnit {base}/></ssc:Unit>')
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


# ---------------------------------------------------------------------- comparison
def compare(result: LibcosimResult, reference, peak_m: float | None = None) -> dict:
    """How a libcosim run differs from a master run (a one-run
    :class:`~turbineshell.core.closed_loop.Trajectory`) of the same case.

    Returns the number of differing heater inputs and commands, the largest
    shell-temperature difference [K] and, with ``peak_m`` (the uncontrolled
    peak deflection [m]), the mid-span peak-to-peak of both in % of it.
    """
    shell, zone = reference.shell_K[..., 0], reference.zone_K[..., 0]
    if result.shell_K.shape != shell.shape:
        raise ValueError("runs of different lengths")
    n = result.shell_K.shape[0] - 1
    out = {
        "steps": n,
        "plant_input_differences": int((result.plant_input[:n] != reference.heater_on[:n, :, 0])
                                       .sum()),
        "command_differences": int((result.heater_command[:n]
                                    != reference.heater_command[:n, :, 0]).sum()),
        "max_abs_shell_K": float(np.abs(result.shell_K - shell).max()),
        "max_abs_zone_K": float(np.abs(result.zone_K - zone).max()),
    }
    mine, theirs = result.deflection_m()[:, -1], reference.deflection_m[:, -1, 0]
    out["max_abs_midspan_m"] = float(np.abs(mine - theirs).max())
    if peak_m:
        out["midspan_ppk_pct"] = float(100 * (mine.max() - mine.min()) / peak_m)
        out["reference_midspan_ppk_pct"] = float(100 * (theirs.max() - theirs.min()) / peak_m)
    return out


def main(argv=None) -> int:
    """``build`` the .ssp, or ``compare`` a libcosim run with the masters and print the numbers."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.interop.ssp", description=__doc__
                                     .split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("build", help=f"package the SSD and the FMUs into {ssp_path()}")
    sub.add_parser("scenarios", help=f"write {PAPER_CONTROLLER_SCENARIO.name} (the paper's "
                                     "controller for libcosim) and the thermocouple-fault "
                                     "scenarios")
    cmp_ = sub.add_parser("compare", help="run in libcosim and compare with the fmpy master")
    cmp_.add_argument("system", choices=("osp", "ssp"))
    cmp_.add_argument("--hours", type=float, default=300.0)
    cmp_.add_argument("--controller", choices=("robust", "paper"), default="robust",
                      help="paper: load the paper-controller scenario too (osp only)")
    args = parser.parse_args(argv)
    dt_s = 60.0
    n = steps_of(args.hours * 3600.0, dt_s) if args.command == "compare" else 0
    if n is None:
        parser.error(f"--hours {args.hours!r} is not a whole number (>= 1) of "
                     f"{dt_s:g} s steps")
    if args.command == "scenarios":
        PAPER_CONTROLLER_SCENARIO.write_text(
            json.dumps(paper_controller_scenario(), indent=2) + "\n")
        print(PAPER_CONTROLLER_SCENARIO)
        for spec, path in SENSOR_SCENARIOS.items():
            path.write_text(json.dumps(sensor_fault_scenario(spec), indent=2) + "\n")
            print(path)
        return 0

    from orchestration.interop.fmus import ensure_built

    fmus = ensure_built()
    if args.command == "build":
        print(build_ssp(ssp_path()))
        return 0
    from orchestration.case.baseline import uncontrolled_baseline
    from orchestration.cosim.master import run_cosimulation
    from turbineshell.faults import parse_faults

    if args.system == "osp":
        case = {"faults": parse_faults(["stuck_on:7@50h"])}
        scenarios = [STUCK_ON_7_SCENARIO]
        if args.controller == "paper":
            from orchestration.case.study import controller_fmu_parameters
            from turbineshell.core.controller import controller_preset

            scenarios.append(PAPER_CONTROLLER_SCENARIO)
            case["controller_parameters"] = controller_fmu_parameters(
                controller_preset("paper"))
        result = run_osp(n, scenarios=scenarios)
    else:
        case = {"plant_parameters": SSD_PLANT_PARAMETERS,
                "controller_parameters": SSD_CONTROLLER_PARAMETERS}
        result = run_ssp(ensure_ssp(fmus), n, dt_s=dt_s)
    peak = uncontrolled_baseline(dt_s, n * dt_s).peak_m
    print(f"libcosim {args.system}: {n} steps in {result.wall_s:.1f} s "
          f"({1e6 * result.wall_s / n:.0f} us/step)")
    for scheme in ("jacobi", "gauss-seidel"):
        start = time.perf_counter()
        reference = run_cosimulation(fmus, duration_s=n * dt_s, dt_s=dt_s, record_every=1,
                                     scheme=scheme, **case)
        wall = time.perf_counter() - start
        print(f"vs fmpy master, {scheme} ({wall:.1f} s): "
              + json.dumps(compare(result, reference, peak), indent=None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
