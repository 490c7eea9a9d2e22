"""Fixed-step co-simulation master over the plant, deflection-estimator and controller FMUs.

Exchange order within communication step ``k`` (``t_k = k * dt``, counted in
integers, so 18 000 steps end exactly at 300 h), the same as the in-process
loop :func:`turbineshell.core.closed_loop.simulate`:

1. plant-parameter faults whose onset is ``t_k`` are set on the plant;
2. the plant's zone temperatures at ``t_k`` go to the estimator (its
   ``T_upper_1..10`` / ``T_lower_1..10``); the estimator steps and returns the
   deflection estimate at the 10 zone stations;
3. the zone temperatures, that estimate, the heater power feedback, the
   blanket temperatures and the end-cell thermocouples (read by the controller
   with ``end_cell_thermocouples``) go to the controller, which steps; at its sample
   instants it updates the relay commands, otherwise it holds them;
4. the commands, with the active input overrides applied (a stuck relay), and
   the controller's isolation-contactor commands go to the plant, which steps
   from ``t_k`` to ``t_k+1``.

Thermocouple faults (sensor overrides) change the zone temperatures on their way
from the plant to the estimator and the controller, by the core's rule
(:class:`turbineshell.core.sensors.Thermocouples`), in both schemes.

That is the Gauss-Seidel exchange (``scheme="gauss-seidel"``, the default).
``scheme="jacobi"`` reproduces libcosim's fixed-step algorithm instead (see
``systems/README.md``): all three FMUs step from ``t_k`` on what the others
returned at ``t_k``, i.e. after step ``k-1``:

1. as above;
2. the estimator gets the zone temperatures at ``t_k``;
3. the controller gets the zone temperatures and the heater power at ``t_k``
   and the estimate the estimator computed in step ``k-1`` (from the
   temperatures at ``t_k-1``); in step 0, the estimator's output after
   initialisation, which is the estimate of the initial state because the
   estimator's inputs are set to the plant's initial temperatures before it
   leaves initialisation, as libcosim's initial value propagation does;
4. the plant gets the commands the controller computed in step ``k-1`` (before
   the first step, the controller's outputs after initialisation), with the
   input overrides active at step ``k`` applied;
5. the three FMUs step from ``t_k`` to ``t_k+1``.

Against the Gauss-Seidel order, the estimate reaching the controller and the
commands reaching the plant are one step late; the plant's outputs (zone
temperatures, heater power) reach the estimator and the controller at ``t_k``
in both schemes.

Evaluation does not use what the controller sees: the true deflection is
computed from the plant's node temperatures (all 24, ends included) with the
core's deflection model.

The ports (which variables, of which type, at which value reference) come from the
FMUs' model descriptions as :mod:`turbineshell.fmu.interface` declares them
(:func:`~turbineshell.fmu.descriptions.variables`, the links of
:data:`~turbineshell.fmu.wiring.LINKS`); an FMU that does not have a declared variable
at its declared value reference and type is refused (:class:`SimulationError`: rebuild).

Every FMI call is status-checked; a failure raises :class:`SimulationError`
naming the FMU instance, the call, the time and what the FMU logged, and all
instances are terminated and freed on every path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestration.cosim.fmi import FmuCallError, FmuInstance
from turbineshell.core import DeflectionModel, ShellParameters
from turbineshell.core.closed_loop import SCHEMES
from turbineshell.core.results import Trajectory
from turbineshell.core.sensors import SensorFaults, SensorNoise, Thermocouples, for_hardware
from turbineshell.core.validation import first_step_at, steps_of
from turbineshell.faults import Fault, FaultSchedule, compile_schedule
from turbineshell.fmu import descriptions
from turbineshell.fmu.interface import N_PER_HALF
from turbineshell.fmu.wiring import links

N = N_PER_HALF


#: Plant parameters that also define the beam of the true-deflection evaluation.
_BEAM_FIELDS = ("span_m", "beam_depth_m", "thermal_expansion_per_K")


class SimulationError(RuntimeError):
    """A co-simulation that could not complete; the message says where and why."""


class _Columns:
    """Named groups of consecutive columns (one FMI port's variables, in order), so the
    loop slices its buffers by name, not by number."""

    def __init__(self, **groups: list[str]):
        self.names, self._slices, start = [], {}, 0
        for key, names in groups.items():
            self.names += names
            self._slices[key] = slice(start, start + len(names))
            start += len(names)

    def __getitem__(self, key: str) -> slice:
        return self._slices[key]

    def index(self, key: str) -> int:
        """The column of a one-variable group."""
        sl = self._slices[key]
        assert sl.stop - sl.start == 1, key
        return sl.start

    def span(self, first: str, last: str) -> slice:
        """The columns from group ``first`` to group ``last``, both included."""
        return slice(self._slices[first].start, self._slices[last].stop)


def _push_if_changed(port, wanted, current):
    """Set the plant's isolation inputs when they change (rarely: once per stuck relay)."""
    if not np.array_equal(wanted, current):
        port.push(wanted)
        return wanted.copy()
    return current


def _never(times):
    """Detection times of the controller FMU (-1: none, an FMU output cannot be NaN) as
    the Python results hold them (NaN: none) [s]."""
    times = np.array(times, dtype=float)
    times[times < 0] = np.nan
    return times


def _apply_input_overrides(cmd, overrides, k):
    out = cmd.copy()
    for zone_index, value, first_step in overrides:
        if k >= first_step:
            out[zone_index] = value
    return out




def run_cosimulation(
    fmus: dict[str, Path],
    *,
    duration_s: float,
    dt_s: float,
    controller_parameters: dict | None = None,
    plant_parameters: dict | None = None,
    faults: list[Fault] | FaultSchedule = (),
    progress=None,
    record_every: int = 10,
    scheme: str = "gauss-seidel",
    noise: SensorNoise | None = None,
    supervisor_resets_s: tuple[float, ...] = (),
) -> Trajectory:
    """Run the closed loop through the three FMUs.

    Parameters
    ----------
    fmus : dict
        Paths of the ``plant``, ``deflection`` and ``controller`` FMUs.
    duration_s, dt_s : float
        Simulated time and communication step [s]; ``duration_s`` must be a
        whole number of steps.
    controller_parameters, plant_parameters : dict, optional
        FMU parameter values by variable name (e.g. ``{"mode": 1}``).
    faults : list of Fault or FaultSchedule
        Parsed faults (:mod:`turbineshell.faults`), compiled here for ``dt_s``, or their
        schedule (:func:`turbineshell.faults.compile_schedule`, for ``dt_s``): the same
        object the in-process loop takes (``simulate(..., faults=schedule)``).
    progress : callable, optional
        Called with the number of steps done since the last call.
    record_every : int
        Keep the controller references every this many steps (everything
        else is kept at every step).
    scheme : {"gauss-seidel", "jacobi"}
        Exchange order (see the module docstring): ``"gauss-seidel"`` (the
        default) or ``"jacobi"``, libcosim's fixed-step order. With
        ``"jacobi"``, ``heater_command[k]`` is what the controller computed in
        step ``k`` and ``heater_on[k]`` the plant's input over step ``k``,
        derived from ``heater_command[k-1]``.
    noise : SensorNoise, optional
        The thermocouples' transmitters (one seed): noise and quantisation of every zone
        and blanket reading the master passes on, as the in-process loop draws them
        (default: exact readings).
    supervisor_resets_s : tuple of float
        Times of the operator's explicit resets of the controller's safe mode [s]: the
        master sets its ``supervisor_reset`` input true over the step from each (the
        controller acts on it at its next sample).

    Returns
    -------
    Trajectory
        One run (trailing runs axis of length 1), every communication point recorded,
        the references every ``record_every`` steps (``reference_time_s``). Fault
        and thermocouple detection times are NaN where none (the FMU's -1 converted).
    """
    if scheme not in SCHEMES:
        raise SimulationError(f"unknown exchange scheme {scheme!r}: valid schemes are "
                              f"{', '.join(SCHEMES)}")
    n_steps = steps_of(duration_s, dt_s)
    if n_steps is None:
        raise SimulationError(
            f"duration {duration_s} s is not a whole number of {dt_s} s steps")
    schedule = (faults if isinstance(faults, FaultSchedule)
                else compile_schedule(faults, dt_s, 2 * N))
    if schedule.dt_s != dt_s or schedule.n_zones != 2 * N:
        raise SimulationError(f"the fault schedule is for {schedule.n_zones} zones and "
                              f"{schedule.dt_s} s steps: this run has {2 * N} and {dt_s} s")
    param_faults = schedule.parameter_changes()
    input_faults = schedule.input_forcing()
    noisy = noise is not None and noise.on
    if noisy and len(noise.seeds) != 1:
        raise SimulationError(f"noise has {len(noise.seeds)} seeds: a co-simulation is one "
                              "run, one seed")
    thermocouples = None
    duplex = bool((controller_parameters or {}).get("duplex_thermocouples", False))
    if schedule.sensor_faults is not None or noisy or duplex:
        sensors = (schedule.sensor_faults if schedule.sensor_faults is not None
                   else SensorFaults.healthy(2 * N, 1))
        try:
            sensors = for_hardware(sensors, duplex)
        except ValueError as error:
            raise SimulationError(str(error)) from None
        thermocouples = Thermocouples(sensors, dt_s, noise)
    initial_plant = dict(plant_parameters or {}) | param_faults.pop(0, {})

    instances: list[FmuInstance] = []
    try:
        plant = _open(instances, fmus["plant"], "plant")
        estimator = _open(instances, fmus["deflection"], "estimator")
        controller = _open(instances, fmus["controller"], "controller")
        plant.initialize(0.0, duration_s, initial_plant)
        estimator_inputs = None
        if scheme == "jacobi":
            # libcosim passes the plant's initial outputs to the estimator while both
            # are in initialisation, so the estimate the controller gets in step 0 is
            # that of the initial state
            zone_inputs = _zone_inputs()
            t0 = plant.get_values(list(zone_inputs))
            estimator_inputs = {b: t0[a] for a, b in zone_inputs.items()}
        estimator.initialize(0.0, duration_s, estimator_inputs)
        controller.initialize(0.0, duration_s, controller_parameters or {})
        # the evaluation beam must be the plant's, whatever the user set on it
        geometry = {k: v for k, v in initial_plant.items() if k in _BEAM_FIELDS}
        resets = {first_step_at(t, dt_s) for t in supervisor_resets_s}
        return _loop(plant, estimator, controller, n_steps, dt_s, param_faults, input_faults,
                     progress, record_every, geometry, scheme == "jacobi", thermocouples,
                     resets)
    except FmuCallError as err:
        raise SimulationError(str(err)) from None
    finally:
        for inst in reversed(instances):
            inst.close()


def _open(instances, path, name) -> FmuInstance:
    inst = FmuInstance(path, name)
    instances.append(inst)
    return inst


def _zone_inputs() -> dict[str, str]:
    """Plant zone-temperature output -> estimator input, zones 1..20 in order (the
    declared links: upper zones to the upper nodes 1..10, lower zones to the lower)."""
    return dict(pair for link in links("plant", "T_zone", "estimator") for pair in link.pairs())


def _names(element: str, key: str) -> list[str]:
    """The variables of the declared group ``key`` of ``element``, in order (from its
    model description, :func:`turbineshell.fmu.descriptions.model_description`)."""
    return [v.name for v in descriptions.variables(element, key)]


def _link_names(start: str, start_group: str, end: str, end_group: str) -> list[str]:
    """The inputs ``end_group`` of ``end`` fed by ``start_group`` of ``start``, as the
    declared link orders them (checked: the whole output group feeds the whole input
    group in their own orders, so the loop copies between buffers slice to slice)."""
    (link,) = [k for k in links(start, start_group, end) if k.end_group == end_group]
    sources, targets = zip(*link.pairs(), strict=True)
    if (list(sources) != _names(start, start_group)
            or list(targets) != _names(end, end_group)):
        raise SimulationError(f"the declared link {start}.{start_group} -> {end}.{end_group} "
                              "does not feed the whole group in order")
    return list(targets)


def _declared_port(inst, element: str, names: list[str]):
    """A port of ``inst`` over the variables ``names`` of ``element``'s model description,
    after checking that the loaded FMU has each at the declared value reference and type
    (an FMU built from another declaration is refused: rebuild it)."""
    declared = [descriptions.variable(element, n) for n in names]
    kinds = {v.type for v in declared}
    if len(kinds) != 1:
        raise SimulationError(f"{element}: a port mixes the types {sorted(kinds)}")
    for v in declared:
        found = inst.variables.get(v.name)
        if found is None or (found.valueReference, found.type) != (v.valueReference, v.type):
            got = "none" if found is None else f"{found.type} at {found.valueReference}"
            raise SimulationError(
                f"{inst.path.name} ({inst.name}): variable {v.name!r} is declared {v.type} at "
                f"value reference {v.valueReference}, the FMU has {got}: rebuild the FMUs "
                "(./build_fmus.sh)")
    return inst.port(names, kinds.pop())


def _port(inst, element: str, key: str):
    """A port over the declared group ``key`` of ``element`` (:func:`_declared_port`)."""
    return _declared_port(inst, element, _names(element, key))


def _loop(plant, estimator, controller, n_steps, dt_s, param_faults, input_faults, progress,
          record_every, geometry, jacobi=False, thermocouples=None, resets=frozenset()):
    pcol = _Columns(**{key: _names("plant", key) for key in (
        "T_zone", "T_upper", "T_lower", "T_end", "T_blanket", "T_rotor", "P_heater",
        "E_heater", "E_loss", "E_stored")})
    plant_out = _declared_port(plant, "plant", pcol.names)
    plant_cmd, plant_isolate = (_port(plant, "plant", "heater_cmd"),
                                _port(plant, "plant", "isolate"))
    est_in = _declared_port(estimator, "estimator", list(_zone_inputs().values()))
    est_out = _port(estimator, "estimator", "y_station")
    # the controller's inputs, each fed as the declared links say
    ccol = _Columns(T_zone=_link_names("plant", "T_zone", "controller", "T_zone"),
                    y_est=_link_names("estimator", "y_station", "controller", "y_est"),
                    P_heater=_link_names("plant", "P_heater", "controller", "P_heater"),
                    T_blanket=_link_names("plant", "T_blanket", "controller", "T_blanket"),
                    T_end=_link_names("plant", "T_end", "controller", "T_end"),
                    T_zone2=_link_names("plant", "T_zone", "controller", "T_zone2"))
    ctrl_in = _declared_port(controller, "controller", ccol.names)
    ctrl_cmd, ctrl_isolate = (_port(controller, "controller", "heater_cmd"),
                              _port(controller, "controller", "isolate"))
    _link_names("controller", "heater_cmd", "plant", "heater_cmd")  # the whole group, in order
    _link_names("controller", "isolate", "plant", "isolate")
    ctrl_ref = _port(controller, "controller", "T_ref")
    ctrl_ops = _port(controller, "controller", "relay_operations")

    rows = np.zeros((n_steps + 1, len(pcol.names)))
    y_est = np.zeros((n_steps + 1, N))
    commands = np.zeros((n_steps + 1, 2 * N), bool)
    inputs = np.zeros((n_steps + 1, 2 * N), bool)
    refs = np.zeros((n_steps // record_every + 1, 2 * N))
    isolated = np.zeros((n_steps + 1, 2 * N), bool)
    out, cin = plant_out.values, ctrl_in.values
    zone, blanket, power, ends = (pcol[k] for k in ("T_zone", "T_blanket", "P_heater",
                                                    "T_end"))
    c_zone, c_est, c_power, c_blanket, c_end, c_zone2 = (ccol[k] for k in (
        "T_zone", "y_est", "P_heater", "T_blanket", "T_end", "T_zone2"))
    rows[0] = plant_out.pull()
    isolate = np.zeros(2 * N, bool)
    if jacobi:  # what the estimator and the controller hold after initialisation
        est_out.pull()
        held_cmd = ctrl_cmd.pull() != 0
        held_isolate = ctrl_isolate.pull() != 0
    k, t = 0, 0.0
    try:
        for k in range(n_steps):
            t = k * dt_s
            if k in param_faults:
                plant.set_values(param_faults[k])
            if k in resets or k - 1 in resets:  # the reset input over one step
                controller.set_values({"supervisor_reset": k in resets})
            read, read_blanket, read_second = (
                (out[zone], out[blanket], None) if thermocouples is None
                else (None if r is None else r[:, 0] for r in thermocouples.read_all(
                    out[zone][:, None], out[blanket][:, None], k)))
            # the second elements of duplex thermocouples (without: the zone's reading)
            second = read if read_second is None else read_second
            if jacobi:
                # every FMU steps from t_k on what the others returned after step k-1
                est_in.values[:] = read
                est_in.push()
                cin[c_zone] = read
                cin[c_est] = est_out.values  # the estimate of step k-1
                cin[c_power] = out[power]
                cin[c_blanket] = read_blanket
                cin[c_end] = out[ends]
                cin[c_zone2] = second
                ctrl_in.push()
                plant_input = (_apply_input_overrides(held_cmd, input_faults, k)
                               if input_faults else held_cmd)
                plant_cmd.push(plant_input)
                isolate = _push_if_changed(plant_isolate, held_isolate, isolate)
                estimator.do_step(t, dt_s)
                controller.do_step(t, dt_s)
                plant.do_step(t, dt_s)
                est_out.pull()
                cmd = held_cmd = ctrl_cmd.pull() != 0
                held_isolate = ctrl_isolate.pull() != 0
            else:
                est_in.values[:] = read
                est_in.push()
                estimator.do_step(t, dt_s)
                est_out.pull()
                cin[c_zone] = read
                cin[c_est] = est_out.values
                cin[c_power] = out[power]
                cin[c_blanket] = read_blanket
                cin[c_end] = out[ends]
                cin[c_zone2] = second
                ctrl_in.push()
                controller.do_step(t, dt_s)
                cmd = ctrl_cmd.pull() != 0
                plant_input = (_apply_input_overrides(cmd, input_faults, k)
                               if input_faults else cmd)
                plant_cmd.push(plant_input)
                isolate = _push_if_changed(plant_isolate, ctrl_isolate.pull() != 0, isolate)
                plant.do_step(t, dt_s)
            rows[k + 1] = plant_out.pull()
            y_est[k] = est_out.values
            commands[k], inputs[k], isolated[k] = cmd, plant_input, isolate
            if k % record_every == 0:  # references only at recorded rows: one FMI call less
                refs[k // record_every] = ctrl_ref.pull()
            if progress is not None and (k + 1) % 600 == 0:
                progress(600)
    except FmuCallError as err:
        raise SimulationError(f"at t = {t / 3600:.3f} h (step {k}): {err}") from None
    if progress is not None:
        progress(n_steps % 600)
    y_est[-1], commands[-1], inputs[-1] = y_est[-2], commands[-2], inputs[-2]
    isolated[-1] = isolated[-2]
    if n_steps % record_every == 0:
        refs[-1] = refs[-2]
    nn = N + 2
    shell = rows[:, pcol.span("T_upper", "T_lower")]
    model = DeflectionModel(ShellParameters(**geometry))
    fault_kind = _port(controller, "controller", "fault_kind").pull()

    def run(a):  # one run: the trailing runs axis of a Trajectory
        return np.asarray(a)[..., None]

    result = Trajectory(
        time_s=np.arange(n_steps + 1) * dt_s,
        shell_K=run(shell),
        blanket_K=run(rows[:, blanket]),
        rotor_K=run(rows[:, pcol.index("T_rotor")]),
        deflection_m=run((model.node_map @ (shell[:, :nn] - shell[:, nn:]).T).T),
        deflection_estimate_m=run(y_est),
        heater_command=run(commands),
        heater_on=run(inputs),
        references_K=run(refs),
        heater_energy_J=run(rows[:, pcol.index("E_heater")]),
        loss_energy_J=run(rows[:, pcol.index("E_loss")]),
        power_W=run(rows[:, power]),
        stored_energy_J=run(rows[:, pcol.index("E_stored")]),
        isolate=run(isolated),
        relay_operations=run(ctrl_ops.pull().astype(int)),
        fault_kind=run(fault_kind.astype(int)),
        fault_time_s=run(_never(_port(controller, "controller", "fault_time").pull())),
        reference_time_s=np.arange(refs.shape[0]) * record_every * dt_s,
        sensor_time_s=run(_never(_port(controller, "controller", "tc_fault_time").pull())),
        safe_time_s=_never(_port(controller, "controller", "safe_time").pull()),
        relearnt_time_s=_never(_port(controller, "controller", "relearn_time").pull()),
        element_out=run(_port(controller, "controller", "tc_element_out").pull().astype(int)),
    )
    return result
