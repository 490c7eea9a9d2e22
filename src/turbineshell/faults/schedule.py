"""The fault schedule: a fault list compiled once, for a run's communication step, into
what every engine consumes (:func:`compile_schedule`, :class:`FaultSchedule`).

A schedule holds, by communication step (onsets rounded up to whole steps,
:func:`onset_step`):

- the plant-parameter faults (failed heaters, air gaps, loss factors) by onset step,
  realised on any base plant as :class:`~turbineshell.core.PlantConditions` at t = 0 and
  ``ConditionsChange`` entries (:meth:`FaultSchedule.conditions`,
  :meth:`FaultSchedule.changes`) or as plant-FMU parameter values
  (:meth:`FaultSchedule.parameter_changes`);
- the input forcing per zone (:attr:`FaultSchedule.forced_input`, -1 none, 0 forced
  off, 1 forced on, from :attr:`FaultSchedule.forced_step`). This is the one
  representation of a stuck relay in the fault model: ``stuck_on`` and ``stuck_off``
  force the plant's heater input, the controller is not told. The fault model never
  sets the plant's ``heater_stuck_on`` parameter (a plant property the plant FMU and the
  core still accept);
- the thermocouple faults (:attr:`FaultSchedule.sensor_faults`, one column of
  :class:`~turbineshell.core.sensors.SensorFaults`, None when healthy);
- the expected isolation: per zone the heater fault the controller should latch
  (:attr:`FaultSchedule.expected_latch`, ``FaultKind.latch``).

The FMU master (``orchestration.cosim.master.run_cosimulation``), the in-process loop
(:func:`turbineshell.core.closed_loop.simulate`, ``faults=``) and the campaign
(:func:`turbineshell.scenarios.run_batch`, the compiled kernel's columns) consume it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from turbineshell.core.parameters import PlantConditions
from turbineshell.core.sensors import SensorFaults
from turbineshell.core.validation import first_step_at
from turbineshell.fmu.descriptions import name_of
from turbineshell.fmu.interface import PLANT_ZONE_CONDITIONS

from .kinds import FAULT_KINDS, N_ZONES, InputOverride, ParameterOverride, SensorOverride


def apply_faults(conditions, faults):
    """``conditions`` with every fault's parameter effect applied, in order.

    Parameters
    ----------
    conditions : PlantConditions
    faults : iterable of Fault
    """
    for fault in faults:
        conditions = fault.apply(conditions)
    return conditions


def forced_inputs(faults, n_zones: int = N_ZONES) -> np.ndarray:
    """The plant input forcing of ``faults`` per zone, whatever their onsets: -1 (the
    command passes), 0 (forced off) or 1 (forced on) (:attr:`FaultSchedule.forced_input`).

    Parameters
    ----------
    faults : iterable of Fault
    n_zones : int, default N_ZONES
        Zones of both halves.
    """
    return compile_schedule(faults, 1.0, n_zones).forced_input


def onset_step(onset_s: float, dt_s: float) -> int:
    """First communication step at or after ``onset_s`` [s] (the master and the
    in-process loop both start a fault there).

    Parameters
    ----------
    onset_s : float
        Onset [s].
    dt_s : float
        Communication step [s].
    """
    return first_step_at(onset_s, dt_s)


def sensor_faults(overrides, dt_s: float, n_zones: int = N_ZONES, runs: int = 1):
    """:class:`~turbineshell.core.sensors.SensorFaults` of one run (``runs`` copies)
    from :class:`SensorOverride` entries, their onsets in whole steps of ``dt_s``.

    Parameters
    ----------
    overrides : iterable of SensorOverride
    dt_s : float
        Communication step [s].
    n_zones : int, default N_ZONES
        Zones of both halves.
    runs : int, default 1
        Copies (columns).
    """


    overrides = list(overrides)
    duplex = any(ov.second for ov in overrides)  # rows for the second elements
    faults = SensorFaults.healthy(n_zones, 1, duplex)
    mode, step = faults.mode.copy(), faults.onset_step.copy()
    bias, drift = faults.bias_K.copy(), faults.drift_K_per_s.copy()
    for ov in overrides:  # the zone thermocouples' rows, the blankets', the second elements'
        i = ov.zone - 1 + (n_zones if ov.blanket else 2 * n_zones if ov.second else 0)
        mode[i], step[i] = ov.mode, onset_step(ov.onset_s, dt_s)
        bias[i], drift[i] = ov.bias_K, ov.drift_K_per_s
    return SensorFaults(*(np.repeat(a, runs, axis=1) for a in (mode, step, bias, drift)),
                        duplex=duplex)


def plant_fmu_parameters(conditions) -> dict:
    """A core ``PlantConditions`` as plant-FMU parameter values (the inverse of to_core).

    Parameters
    ----------
    conditions : PlantConditions
    """
    params = {}
    for name in PLANT_ZONE_CONDITIONS:
        for zone, value in enumerate(getattr(conditions, name), start=1):
            params[name_of("plant", name, zone)] = value
    for name in conditions.scalar_factor_names():
        params[name_of("plant", name)] = getattr(conditions, name)
    return params


@dataclass(frozen=True, eq=False)
class FaultSchedule:
    """One run's faults, compiled for its communication step (:func:`compile_schedule`).

    Attributes
    ----------
    faults : tuple of Fault
        The faults, in the given order.
    dt_s : float
        Communication step the onsets are counted in [s].
    n_zones : int
        Zones of both halves.
    plant_steps : tuple of (int, tuple of Fault)
        The plant-parameter faults by onset step, steps ascending.
    forced_input : ndarray of int, shape (n_zones,)
        The plant input forced per zone: -1 none, 0 off (relay stuck open), 1 on (stuck
        closed).
    forced_step : ndarray of int, shape (n_zones,)
        First step of each forcing (0 where none).
    sensor_faults : SensorFaults or None
        The thermocouple faults, one column (None: healthy thermocouples).
    expected_latch : ndarray of int8, shape (n_zones,)
        The heater fault the controller should latch per zone (``FAULT_*``, 0 none).
    """

    faults: tuple
    dt_s: float
    n_zones: int
    plant_steps: tuple
    forced_input: np.ndarray
    forced_step: np.ndarray
    sensor_faults: SensorFaults | None
    expected_latch: np.ndarray

    @property
    def specs(self) -> tuple[str, ...]:
        """The faults in the grammar (``Fault.spec``)."""
        return tuple(f.spec for f in self.faults)

    @property
    def from_start(self) -> bool:
        """Whether every plant-parameter fault and every input forcing starts at step 0
        (the run is one stretch, :meth:`segments`)."""
        return (all(step == 0 for step, _ in self.plant_steps)
                and not (self.forced_step[self.forced_input >= 0] > 0).any())

    def conditions(self, base=None) -> PlantConditions:
        """The plant at t = 0: ``base`` (default: the nominal plant) with the faults of
        step 0.

        Parameters
        ----------
        base : PlantConditions, optional
            The plant the faults act on (a variability draw, say).
        """
        base = PlantConditions(n_zones=self.n_zones) if base is None else base
        for step, faults in self.plant_steps:
            if step == 0:
                base = apply_faults(base, faults)
        return base

    def changes(self, base=None) -> tuple:
        """The plant-parameter faults after t = 0 as ``ConditionsChange`` entries of
        :func:`~turbineshell.core.closed_loop.simulate` (one condition each).

        Parameters
        ----------
        base : PlantConditions, optional
            The plant the faults act on (default: the nominal plant).
        """
        from turbineshell.core.closed_loop import ConditionsChange

        conditions, out = self.conditions(base), []
        for step, faults in self.plant_steps:
            if step > 0:
                conditions = apply_faults(conditions, faults)
                out.append(ConditionsChange(step=step, conditions=(conditions,)))
        return tuple(out)

    def segments(self, base=None) -> list[tuple[int, PlantConditions, np.ndarray]]:
        """The run cut where its plant or its forced inputs change:
        ``(first step, plant conditions, forced input per zone)`` of each stretch, steps
        ascending, the first at step 0 (``conditions`` and ``forced_input`` as they
        stand over the stretch; -1 where a zone is not forced). What the compiled
        kernel steps through; one stretch when every fault starts at t = 0.

        Parameters
        ----------
        base : PlantConditions, optional
            The plant the faults act on (default: the nominal plant).
        """
        forcing = self.forced_input >= 0
        starts = sorted({0} | {step for step, _ in self.plant_steps}
                        | {int(step) for step in self.forced_step[forcing]})
        conditions, changes = self.conditions(base), dict(self.plant_steps)
        out = []
        for start in starts:
            if start > 0 and start in changes:
                conditions = apply_faults(conditions, changes[start])
            forced = np.where(forcing & (self.forced_step <= start), self.forced_input, -1)
            out.append((start, conditions, forced))
        return out

    def parameter_changes(self) -> dict[int, dict]:
        """Step -> plant-FMU parameter values set there (values on the nominal plant,
        ``FaultKind.overrides``), steps ascending: what the FMU master sets."""
        out: dict[int, dict] = {}
        for step, faults in self.plant_steps:
            for fault in faults:
                for ov in fault.overrides():
                    out.setdefault(step, {})[ov.variable] = ov.value
        return out

    def input_forcing(self) -> list[tuple[int, bool, int]]:
        """``(zone index, forced value, first step)`` of each forced zone, zones
        ascending: the FMU master's view of :attr:`forced_input`."""
        return [(int(z), bool(self.forced_input[z]), int(self.forced_step[z]))
                for z in np.flatnonzero(self.forced_input >= 0)]

    def loop_arguments(self, base=None) -> dict:
        """The schedule as the keyword arguments of
        :func:`~turbineshell.core.closed_loop.simulate` for one run: ``conditions``,
        ``changes``, ``input_override``, ``input_override_step`` (shape
        ``(n_zones, 1)``) and ``sensor_faults``.

        Parameters
        ----------
        base : PlantConditions, optional
            The plant the faults act on (default: the nominal plant).
        """
        return {
            "conditions": self.conditions(base),
            "changes": self.changes(base),
            "input_override": self.forced_input[:, None].copy(),
            "input_override_step": self.forced_step[:, None].copy(),
            "sensor_faults": self.sensor_faults,
        }


def compile_schedule(faults, dt_s: float, n_zones: int = N_ZONES) -> FaultSchedule:
    """Compile ``faults`` once, for the communication step ``dt_s``, into the
    :class:`FaultSchedule` the engines consume (the one dispatcher of the fault model).

    Parameters
    ----------
    faults : iterable of Fault
        Parsed faults (``parse_faults``), or a scenario's.
    dt_s : float
        Communication step [s]; onsets are rounded up to whole steps.
    n_zones : int, default N_ZONES
        Zones of both halves.
    """
    faults = tuple(faults)
    by_step: dict[int, list] = {}
    forced = np.full(n_zones, -1)
    forced_step = np.zeros(n_zones, int)
    sensors, latch = [], np.zeros(n_zones, np.int8)
    for fault in faults:
        kind = FAULT_KINDS[fault.kind]
        if kind.latch:
            latch[[z - 1 for z in fault.zones]] = kind.latch
        overrides = fault.overrides()
        if any(isinstance(ov, ParameterOverride) for ov in overrides):
            by_step.setdefault(onset_step(fault.onset_s, dt_s), []).append(fault)
        for ov in overrides:
            if isinstance(ov, InputOverride):
                forced[ov.zone - 1] = int(ov.value)
                forced_step[ov.zone - 1] = onset_step(ov.onset_s, dt_s)
            elif isinstance(ov, SensorOverride):
                sensors.append(ov)
    return FaultSchedule(
        faults=faults, dt_s=dt_s, n_zones=n_zones,
        plant_steps=tuple((s, tuple(by_step[s])) for s in sorted(by_step)),
        forced_input=forced, forced_step=forced_step,
        sensor_faults=sensor_faults(sensors, dt_s, n_zones) if sensors else None,
        expected_latch=latch)


def to_core(faults, dt_s: float, n_zones: int = N_ZONES) -> dict:
    """The same faults as arguments of :func:`turbineshell.core.closed_loop.simulate`:
    ``compile_schedule(faults, dt_s, n_zones).loop_arguments()``.

    Parameters
    ----------
    faults : iterable of Fault
    dt_s : float
        Communication step [s]; onsets are rounded up to whole steps.
    n_zones : int, default N_ZONES
        Zones of both halves.
    """
    return compile_schedule(faults, dt_s, n_zones).loop_arguments()


@dataclass(frozen=True)
class BatchColumns:
    """The schedules of a batch's runs as the batch engines' columns
    (:func:`batch_columns`).

    Attributes
    ----------
    segments : list of list of (int, PlantConditions, ndarray)
        Each run's stretches (:meth:`FaultSchedule.segments`): its plant and forced
        inputs from each onset on.
    sensor_faults : SensorFaults
        The thermocouple faults, healthy columns where none.
    expected_latch : ndarray of int8, shape (n_zones, n_runs)
        The expected latches (:attr:`FaultSchedule.expected_latch`).
    """

    segments: list
    sensor_faults: SensorFaults
    expected_latch: np.ndarray

    @property
    def conditions(self) -> list:
        """Each run's plant at t = 0 (its first stretch's), its base with its faults."""
        return [run[0][1] for run in self.segments]

    @property
    def input_override(self) -> np.ndarray:
        """The inputs forced from t = 0 (the first stretch's), ``(n_zones, n_runs)``, -1
        where none."""
        return np.array([run[0][2] for run in self.segments]).T


def batch_columns(schedules, bases, dt_s: float) -> BatchColumns:
    """One :class:`FaultSchedule` per run, realised on its base plant, as the columns of
    a batch, every fault at its onset: what :func:`turbineshell.batch.simulate_batch`
    and the campaign's batches consume.

    Parameters
    ----------
    schedules : sequence of FaultSchedule
        One per run, compiled for ``dt_s``.
    bases : sequence of PlantConditions
        One per run: the plants the faults act on.
    dt_s : float
        The batch's step [s].

    Raises
    ------
    ValueError
        For a schedule compiled for another step or for another number of zones.
    """
    schedules, bases = list(schedules), list(bases)
    if len(schedules) != len(bases):
        raise ValueError(f"{len(schedules)} schedules for {len(bases)} base plants")
    if not schedules:
        raise ValueError("schedules is empty: a batch needs at least one run")
    n_zones = schedules[0].n_zones
    for schedule in schedules:
        if schedule.dt_s != dt_s or schedule.n_zones != n_zones:
            raise ValueError(f"faults {' '.join(schedule.specs)!r}: a batch takes schedules "
                             f"of {n_zones} zones compiled for its step ({dt_s} s)")
    # rows for the duplex thermocouples' second elements if any run has a fault of one
    duplex = any(s.sensor_faults is not None and s.sensor_faults.duplex for s in schedules)
    sensors = SensorFaults.healthy(n_zones, len(schedules), duplex)
    arrays = [sensors.mode.copy(), sensors.onset_step.copy(), sensors.bias_K.copy(),
              sensors.drift_K_per_s.copy()]
    for i, schedule in enumerate(schedules):
        column = schedule.sensor_faults
        if column is not None:
            column = column.with_second_elements() if duplex else column
            for a, name in zip(arrays, ("mode", "onset_step", "bias_K", "drift_K_per_s"),
                               strict=True):
                a[:, i] = getattr(column, name)[:, 0]
    return BatchColumns(
        segments=[s.segments(b) for s, b in zip(schedules, bases, strict=True)],
        sensor_faults=SensorFaults(*arrays, duplex=duplex),
        expected_latch=np.array([s.expected_latch for s in schedules]).T)
