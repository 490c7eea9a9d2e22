"""Running the closed loop in libcosim (libcosimpy): from the OSP-IS configuration or
an SSP package, with libcosim scenarios, into a :class:`LibcosimResult` laid out like
the master's one-run :class:`~turbineshell.core.results.Trajectory`, so the two compare
row by row. libcosim's fixed-step algorithm is Jacobi; ``run_cosimulation(...,
scheme="jacobi")`` reproduces it (``systems/README.md``).
"""

from __future__ import annotations

import ctypes
import gc
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestration.interop.fmus import fmu_path
from orchestration.interop.systems import (
    _OSP_NS,
    ELEMENTS,
    OSP_CONFIG,
    LibcosimError,
    N,
    by_element,
    check_scenario,
    osp_sources,
)
from turbineshell.fmu.interface import CONTROLLER, PLANT


# ---------------------------------------------------------------------- libcosim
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


