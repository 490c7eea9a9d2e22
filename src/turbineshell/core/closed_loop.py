"""The closed loop of plant, deflection estimator and controller, in process.

This is the same loop the co-simulation master runs over the three FMUs, in
the same order, on the same core, vectorised over runs (trailing axis), so a
batch of scenarios costs one set of array operations per step.

Order within communication step ``k`` (time ``t_k = k dt``), identical to
``orchestration.cosim.master``:

1. read the plant's zone temperatures at ``t_k``;
2. at controller sample instants (every ``sample_period_s``): estimate the
   deflection from the zone temperatures alone (end cells from their
   neighbours), run the controller, hold the heater commands;
3. apply input overrides (a stuck relay forces its heater on from its onset,
   the controller is not told) and step the plant from ``t_k`` to ``t_k+1``
   with the commands held.

Evaluation uses the *true* deflection from all shell nodes, independent of
what the controller sees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import rules
from .controller import MODE_FULL, MODE_OFF, CascadedController, ControllerParameters, hold_reached
from .counting import ByteCounts
from .deflection import DeflectionModel
from .parameters import HotShutdownProfile, PlantConditions, ShellParameters
from .sensors import SensorFaults, Thermocouples
from .thermal import FusedStepper, ThermalModel
from .validation import check_int_range, check_range, whole_steps


@dataclass(frozen=True)
class ConditionsChange:
    """Plant conditions that take effect at a communication step (a fault onset).

    Parameters
    ----------
    step : int
        First communication step (``t = step * dt``) the new conditions apply to.
    conditions : tuple of PlantConditions
        One per run.
    """

    step: int
    conditions: tuple


@dataclass
class Trajectory:
    """Recorded time series of closed-loop runs: the one result type of a run, from the
    in-process loop (:func:`simulate`, a batch) and from the FMU master
    (:func:`orchestration.cosim.master.run_cosimulation`, one run). Every array but the
    times carries a trailing runs axis.

    Attributes
    ----------
    time_s : ndarray, shape (n_rec,)
    shell_K : ndarray, shape (n_rec, 2 (n + 2), n_runs)
        Upper nodes then lower nodes [K].
    blanket_K : ndarray, shape (n_rec, 2 n, n_runs)
    rotor_K : ndarray, shape (n_rec, n_runs)
    deflection_m : ndarray, shape (n_rec, n + 1, n_runs)
        True deflection at the zone stations and mid-span [m].
    deflection_estimate_m : ndarray, shape (n_rec, n, n_runs)
        The controller's estimate at the zone stations [m].
    heater_command : ndarray, shape (n_rec, 2 n, n_runs)
        Controller outputs held over the step starting at each record (bool).
    heater_on : ndarray, shape (n_rec, 2 n, n_runs)
        Effective heater states after overrides and faults (bool): the plant's input.
    references_K : ndarray, shape (n_ref, 2 n, n_runs)
        At ``reference_time_s`` (by default at every record).
    heater_energy_J, loss_energy_J : ndarray, shape (n_rec, n_runs)
    power_W : ndarray, shape (n_rec, 2 n, n_runs), optional
        Heater power over the step ending at each record (the FMU master records it).
    stored_energy_J : ndarray, shape (n_rec, n_runs), optional
    isolate : ndarray, shape (n_rec, 2 n, n_runs), optional
        Isolation contactors commanded open over the step from each record (bool).
    relay_operations : ndarray, shape (2 n, n_runs), optional
        Relay closings per zone over the run.
    fault_kind : ndarray, shape (2 n, n_runs), optional
        Latched heater fault per zone at the end (``controller.FAULT_*``).
    fault_time_s : ndarray, shape (2 n, n_runs), optional
        When it was latched [s], -1 where none.
    reference_time_s : ndarray, shape (n_ref,), optional
    sensor_time_s : ndarray, shape (2 n, n_runs), optional
        When the controller flagged each zone thermocouple [s], -1 where never.
    """

    time_s: np.ndarray
    shell_K: np.ndarray
    blanket_K: np.ndarray
    rotor_K: np.ndarray
    deflection_m: np.ndarray
    deflection_estimate_m: np.ndarray
    heater_command: np.ndarray
    heater_on: np.ndarray
    references_K: np.ndarray
    heater_energy_J: np.ndarray
    loss_energy_J: np.ndarray
    power_W: np.ndarray | None = None
    stored_energy_J: np.ndarray | None = None
    isolate: np.ndarray | None = None
    relay_operations: np.ndarray | None = None
    fault_kind: np.ndarray | None = None
    fault_time_s: np.ndarray | None = None
    reference_time_s: np.ndarray | None = None
    sensor_time_s: np.ndarray | None = None

    @property
    def zone_K(self) -> np.ndarray:
        """Thermocouple (heated element) temperatures, zone 1 first, shape
        (n_rec, 2 n, n_runs) [K]."""
        nn = self.shell_K.shape[1] // 2
        return np.concatenate([self.shell_K[:, 1:nn - 1], self.shell_K[:, nn + 1:-1]], axis=1)

    def peak_to_peak_m(self) -> np.ndarray:
        """Mid-span peak-to-peak true deflection of each run, shape (n_runs,) [m]."""
        mid = self.deflection_m[:, -1]
        return mid.max(axis=0) - mid.min(axis=0)


@dataclass
class LoopSummary:
    """Per-run metrics accumulated at every step (no recording needed).

    All arrays have shape ``(n_runs,)`` unless stated.
    """

    mid_max_m: np.ndarray
    mid_min_m: np.ndarray
    abs_max_m: np.ndarray
    relay_operations: np.ndarray = field(repr=False)  # (2 n, n_runs) relay closings commanded
    blanket_max_K: np.ndarray = None
    heater_energy_J: np.ndarray = None
    hold_time_s: np.ndarray = None  # first time a station's cooler zone reached its hold
    #: (2 n, n_runs) latched heater fault per zone (controller.FAULT_*), None if not tracked
    fault_kind: np.ndarray = field(default=None, repr=False)
    #: (2 n, n_runs) time the controller latched it [s] (NaN: none)
    detection_time_s: np.ndarray = field(default=None, repr=False)
    #: (2 n, n_runs) time the controller flagged each thermocouple [s] (NaN: never)
    sensor_time_s: np.ndarray = field(default=None, repr=False)
    #: (2 n, n_runs) largest |residual| of each thermocouple [K] (None without the check)
    residual_max_K: np.ndarray = field(default=None, repr=False)
    #: (2 n, n_runs) largest change of each residual between samples [K] (idem)
    jump_max_K: np.ndarray = field(default=None, repr=False)

    def peak_to_peak(self, normaliser_m: float) -> np.ndarray:
        """Mid-span peak-to-peak deflection as a fraction of ``normaliser_m``."""
        return (self.mid_max_m - self.mid_min_m) / normaliser_m


def relay_closings(heater_command: np.ndarray) -> np.ndarray:
    """Where a relay closed: ``True`` at record ``k`` of a zone commanded on there and off
    at record ``k - 1`` (off before the first), same shape as ``heater_command``."""
    return np.diff(heater_command.astype(np.int8), axis=0, prepend=0) > 0


def summary_of(trajectory: Trajectory, controller: ControllerParameters | None = None
               ) -> LoopSummary:
    """The :class:`LoopSummary` of recorded runs, by the rules the loop applies as it
    runs: the campaign's summary type, for the FMU master's run too.

    Extremes are over the recorded rows, so they equal the loop's own summary when
    every step was recorded (the master records every step). Relay operations are the
    controller's count when the trajectory has it, else the off-to-on switchings of the
    recorded commands. ``controller`` gives the time to hold (else NaN).
    """
    mid = trajectory.deflection_m[:, -1]
    runs = mid.shape[-1]
    if trajectory.relay_operations is not None:
        operations = trajectory.relay_operations
    else:
        operations = relay_closings(trajectory.heater_command).sum(axis=0)
    hold = np.full(runs, np.nan)
    if controller is not None:
        reached = hold_reached(controller, np.moveaxis(trajectory.zone_K, 0, 1))  # (rec, runs)
        hit = reached.any(axis=0)
        hold[hit] = trajectory.time_s[np.argmax(reached, axis=0)[hit]]
    return LoopSummary(
        mid_max_m=mid.max(axis=0),
        mid_min_m=mid.min(axis=0),
        abs_max_m=np.abs(trajectory.deflection_m).max(axis=(0, 1)),
        relay_operations=operations,
        blanket_max_K=trajectory.blanket_K.max(axis=(0, 1)),
        heater_energy_J=trajectory.heater_energy_J[-1],
        hold_time_s=hold,
        fault_kind=trajectory.fault_kind,
        detection_time_s=None if trajectory.fault_time_s is None else
        np.where(trajectory.fault_time_s >= 0, trajectory.fault_time_s, np.nan),
        sensor_time_s=None if trajectory.sensor_time_s is None else
        np.where(trajectory.sensor_time_s >= 0, trajectory.sensor_time_s, np.nan),
    )


def simulate(
    params: ShellParameters,
    profile: HotShutdownProfile,
    controller: ControllerParameters,
    conditions=None,
    *,
    n_runs: int | None = None,
    duration_s: float = 300 * 3600.0,
    dt_s: float = 60.0,
    input_override: np.ndarray | None = None,
    input_override_step: np.ndarray | None = None,
    changes: tuple[ConditionsChange, ...] = (),
    sensor_faults: SensorFaults | None = None,
    record_every: int = 0,
    track_hold: bool = True,
    gemm_groups: int | None = None,
) -> tuple[LoopSummary, Trajectory | None]:
    """Run the closed loop for a batch of runs.

    Parameters
    ----------
    params, profile : ShellParameters, HotShutdownProfile
    controller : ControllerParameters
        ``mode = MODE_OFF`` gives the uncontrolled cooldown.
    conditions : PlantConditions or sequence of PlantConditions, optional
        Plant faults and variability at ``t = 0``, shared or one per run.
    n_runs : int, optional
        Number of runs when ``conditions`` is shared.
    duration_s, dt_s : float
        Simulated time and communication step [s]; the duration must be a
        whole number of steps, and the controller sample period a whole
        number of steps too.
    input_override : ndarray of int, shape (2 n, n_runs), optional
        Plant-input overrides, the controller is not told: 1 = relay stuck
        closed (heater forced on), 0 = stuck open (forced off), -1 = none.
    input_override_step : ndarray of int, shape (2 n, n_runs), optional
        First step of each override (default 0).
    changes : tuple of ConditionsChange
        Plant-parameter faults with an onset after ``t = 0``.
    sensor_faults : SensorFaults, optional
        Thermocouple faults: what the controller and its deflection estimate read
        (:mod:`turbineshell.core.sensors`); the plant is not changed.
    record_every : int
        Record every this many steps (0: no trajectory, summary only).
    track_hold : bool
        Track the time to hold (a few array operations per step).
    gemm_groups : int, optional
        Step up to this many distinct systems group by group with dense
        products (default ``ThermalModel.GEMM_GROUPS``); beyond, run by run.
        Batch studies pass 1 so that a run's arithmetic never depends on which
        other runs share its batch.

    Returns
    -------
    (LoopSummary, Trajectory or None)
    """
    dt_s = check_range("dt_s", dt_s, 1e-3, 1e6)
    n_steps = whole_steps("duration_s", duration_s, dt_s)
    sample_every = whole_steps("sample_period_s", controller.sample_period_s, dt_s)
    check_int_range("record_every", record_every, 0, max(n_steps, 1))
    model = ThermalModel(params, conditions, n_runs=n_runs, gemm_groups=gemm_groups)
    runs, lay, n = model.n_runs, model.layout, params.n_zones_per_half
    defl = DeflectionModel(params)
    estimate_map = defl.zone_estimate_map(n)
    outputs = OutputMap(defl, estimate_map, controller, lay)
    ctrl = CascadedController(controller, runs)
    override = (np.full((2 * n, runs), -1) if input_override is None
                else np.broadcast_to(np.asarray(input_override), (2 * n, runs)))
    onset = (np.zeros((2 * n, runs), int) if input_override_step is None
             else np.broadcast_to(np.asarray(input_override_step), (2 * n, runs)))
    onset_steps = {int(s) for s in np.unique(onset[override >= 0])}
    pending = sorted(changes, key=lambda c: c.step)

    n_rec = n_steps // record_every + 1 if record_every else 0
    rec = _allocate(n_rec, lay, n, runs) if record_every else None
    stats = _RunningStats(defl.n_stations, 2 * n, runs)
    cmd = ctrl.heater_on
    y_est = np.zeros((n, runs))
    hold_time = np.full(runs, np.nan)
    plant = _Plant(model, model.initial_state(profile), dt_s, track_loss=bool(record_every))
    no_override = np.zeros((2 * n, runs), bool)
    effective = np.zeros((2 * n, runs), bool)  # heater inputs after overrides and faults
    inputs = _PlantInputs(plant.model, no_override, no_override)
    full = controller.mode == MODE_FULL
    isolating = params.isolation_contactors and controller.isolation
    isolated = no_override
    thermocouples = None
    if sensor_faults is not None and sensor_faults.any:
        if sensor_faults.mode.shape[0] != 2 * n:
            raise ValueError(f"sensor_faults has {sensor_faults.mode.shape[0]} zones: "
                             f"expected {2 * n}")
        thermocouples = Thermocouples(sensor_faults, dt_s)
    for k in range(n_steps + 1):
        while pending and pending[0].step == k:
            model = _switch_conditions(model, params, pending.pop(0), runs)
            plant = _Plant(model, plant.state(), dt_s, plant.track_loss)
            inputs = _PlantInputs(model, inputs.forced_on, inputs.forced_off)
        if k in onset_steps:  # an input override starts: recompute the masks once
            active = (override >= 0) & (k >= onset)
            inputs = _PlantInputs(plant.model, active & (override == 1), active & (override == 0))
        sample = k < n_steps and k % sample_every == 0
        zone = plant.zone
        y_true, control = outputs.evaluate(plant, with_correction=sample and full)
        reading = zone if thermocouples is None else thermocouples.read(zone, k)
        if thermocouples is not None and sample and full:
            control = control + outputs.reading_rows @ (reading - zone)
        stats.update(y_true, plant.blankets)
        if track_hold:
            hold_time[np.isnan(hold_time) & hold_reached(controller, zone)] = k * dt_s
        if k == n_steps:
            break
        if sample:
            if record_every and controller.mode != MODE_OFF:
                y_est = estimate_map @ reading  # only recorded: the loop uses the correction
            previous = cmd
            correction, rate = (control[:n], control[n:]) if full else (None, None)
            cmd = ctrl.execute(reading, correction_K=correction,
                               integral_rate_K_per_s=rate if controller.has_integral else None,
                               drawing=effective, t_blanket_K=plant.blankets,
                               time_s=k * dt_s)
            stats.count_relay_operations(cmd, previous)
            if isolating:
                isolated = ctrl.isolate
        # the state at t_k is read before the step's inputs are set: the fused stepper
        # counts a step's heater energy when its inputs are set
        recording = record_every and k % record_every == 0
        state = plant.state() if recording else None
        # plant input (overrides, the controller not told), then the plant's own faults
        # and the isolation contactors; ``effective`` is also the next power feedback
        plant.set_inputs(inputs.apply(cmd, isolated, out=effective))
        if recording:
            _record(rec, k // record_every, k * dt_s, state, lay, y_true, y_est, cmd,
                    plant.inputs > 0.5, ctrl.references)
        plant.advance()
    final = plant.state()  # at t_end, before any inputs for a step that is not taken
    if record_every and n_steps % record_every == 0:
        plant.set_inputs(inputs.apply(cmd, isolated, out=effective))
        _record(rec, n_rec - 1, n_steps * dt_s, final, lay, y_true, y_est, cmd,
                plant.inputs > 0.5, ctrl.references)
    summary = stats.summary(final[lay.heater_energy], hold_time)
    summary.fault_kind = ctrl.fault_kind.copy()
    summary.detection_time_s = ctrl.detection_time_s.copy()
    summary.sensor_time_s = ctrl.sensor_detection_time_s.copy()
    if ctrl.check is not None:
        summary.residual_max_K = ctrl.check.residual_max_K.copy()
        summary.jump_max_K = ctrl.check.jump_max_K.copy()
    trajectory = None
    if record_every:
        trajectory = Trajectory(**rec, sensor_time_s=np.nan_to_num(
            ctrl.sensor_detection_time_s, nan=-1.0))
    return summary, trajectory


class _Plant:
    """The plant state of a batch, stepped by one dense product when the runs share a
    system (the zone elements then come first, one contiguous view), else by
    :meth:`ThermalModel.step`.

    After every step :attr:`zone`, :attr:`shell`, :attr:`blankets` (views when fused,
    made once per buffer) and :attr:`inputs` (write the next heater inputs, 0.0/1.0,
    here) refer to the current state; :attr:`parity` says which buffer is current.
    """

    def __init__(self, model: ThermalModel, x: np.ndarray, dt_s: float, track_loss: bool):
        lay = model.layout
        self.model, self.dt_s, self.layout = model, dt_s, lay
        self.track_loss = track_loss
        nn, n = lay.nodes_per_half, lay.n_zones_per_half
        if model.n_groups == 1:
            # upper end cells, upper zones, lower zones, lower end cells, then the rest in
            # model order: the zone elements, and each half's differential partners, are
            # contiguous rows (views and slices instead of gathers at every step)
            order = np.concatenate([[0, nn - 1], lay.zone_nodes, [nn, 2 * nn - 1],
                                    np.arange(lay.shell.stop, lay.n_temperatures)])
            self.fused = FusedStepper(model, x, dt_s, order=order, track_loss=track_loss)
            self.shell_order = order[: lay.shell.stop]
            zone_rows = slice(2, 2 + 2 * n)
            self._views = []
            for parity in (0, 1):
                t = self.fused.temperatures_of(parity)
                self._views.append((t[zone_rows], t[lay.shell], t[lay.blankets],
                                    self.fused.inputs_of(parity)))
        else:
            self.fused = None
            self.shell_order = np.arange(lay.shell.stop)
            self._x = x
            self._inputs = np.zeros((lay.n_zones, x.shape[1]))
        self._refresh()

    def _refresh(self) -> None:
        if self.fused is not None:
            self.parity = self.fused.parity
            self.zone, self.shell, self.blankets, self.inputs = self._views[self.parity]
        else:
            lay, x = self.layout, self._x
            self.parity = None
            self.zone, self.shell, self.blankets = x[lay.zone_nodes], x[lay.shell], x[lay.blankets]
            self.inputs = self._inputs

    def state(self) -> np.ndarray:
        """The state in the model's layout (a copy when fused)."""
        return self.fused.state() if self.fused is not None else self._x

    def set_inputs(self, heater_on: np.ndarray) -> None:
        """Set the next step's heater inputs from booleans."""
        if self.fused is not None:
            self.fused.set_inputs(heater_on)
        else:
            np.copyto(self._inputs, heater_on)

    def advance(self) -> None:
        if self.fused is not None:
            self.fused.advance()
        else:
            self._x = self.model.step(self._x, self._inputs, self.dt_s)
        self._refresh()


def input_masks(model: ThermalModel, forced_on: np.ndarray, forced_off: np.ndarray):
    """``(pass_, on)`` such that the effective heater inputs are ``(cmd & pass_) | on``,
    from the plant's own faults and the input overrides (booleans ``(n_zones, n_runs)``)."""
    pass_ = ~model.failed & ~forced_off
    return pass_, (forced_on & pass_) | model.stuck_on


class _PlantInputs:
    """Effective heater inputs ``(((cmd | forced_on) & ~forced_off & working) | stuck)
    & ~isolated``.

    That is :func:`~turbineshell.core.rules.effective_heater` on ``(cmd, pass_, on,
    isolated)`` with the override masks folded once per fault onset; the terms that
    are all false or all true are dropped, because this runs at every step of every run.
    """

    def __init__(self, model: ThermalModel, forced_on: np.ndarray, forced_off: np.ndarray):
        self.forced_on, self.forced_off = forced_on, forced_off
        pass_, on = input_masks(model, forced_on, forced_off)
        self._pass = None if pass_.all() else pass_
        self._on = on if on.any() else None

    def apply(self, cmd: np.ndarray, isolated: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The effective inputs for the commands ``cmd`` and the open contactors
        ``isolated`` into the boolean ``out``."""
        if self._pass is None and self._on is None and not isolated.any():
            np.copyto(out, cmd)
            return out
        pass_ = True if self._pass is None else self._pass
        on = False if self._on is None else self._on
        out[:] = rules.effective_heater(cmd, pass_, on, isolated)
        return out


class OutputMap:
    """True deflection at every station and, at controller samples, the outer-loop
    correction, with one small product on the upper-minus-lower node differences.

    Rows ``[0, n)``: ``-K E`` on the zone differentials (``E`` the estimate map from
    the zone thermocouples, which sees only ``T_u,j - T_l,j``), so that
    ``c = K y_des - K E dT_zone``; with integral action rows ``[n, 2 n)`` the same for
    ``K_i`` (the integral's rate); then (from ``n_control``) ``n_st`` rows of the true
    deflection map on all node differentials, ends included.
    """

    def __init__(self, defl: DeflectionModel, estimate_map: np.ndarray,
                 cp: ControllerParameters, lay):
        n, nn = cp.n_zones_per_half, lay.nodes_per_half
        ends = np.array([0, nn - 1])
        # differential rows: the n zone stations, then the two unheated end cells
        self.node_of_row = np.concatenate([np.arange(1, n + 1), ends])
        # the estimate map acts on the zone temperatures as E_u T_u + E_l T_l, E_l = -E_u
        if not np.allclose(estimate_map[:, n:], -estimate_map[:, :n], rtol=0, atol=1e-18):
            raise ValueError("the deflection estimate is not a map of zone differentials")
        # controller rows: K (y_des - E dT), then (with integral action) K_i (y_des - E dT)
        gains = [cp.gain_matrix] + ([cp.integral_matrix] if cp.has_integral else [])
        self.n_control = len(gains) * n
        #: what a zone reading's error adds to the controller rows, -[K; K_i] E
        #: (n_control, 2 n) [K/K and K/(K s)]: thermocouple faults and their replacement
        self.reading_rows = -np.concatenate(gains) @ estimate_map
        control = np.zeros((self.n_control, n + 2))
        control[:, :n] = -np.concatenate(gains) @ estimate_map[:, :n]
        self.n = n
        self.matrix = np.concatenate([control, defl.node_map[:, self.node_of_row]])
        self.true_matrix = np.ascontiguousarray(self.matrix[self.n_control:])
        self.offset = np.concatenate(gains) @ cp.desired_deflection
        self.has_offset = bool(np.any(self.offset != 0.0))
        self._plant = None

    def _bind(self, plant: _Plant) -> None:
        """Row indices of the upper and lower nodes of each differential in ``plant.shell``."""
        position = np.empty(plant.shell_order.size, int)
        position[plant.shell_order] = np.arange(plant.shell_order.size)
        nn = plant.layout.nodes_per_half
        upper, lower = position[self.node_of_row], position[nn + self.node_of_row]
        n = self.n
        self._slices = [_as_slice(upper[:n]), _as_slice(lower[:n]),
                        _as_slice(upper[n:]), _as_slice(lower[n:])]
        if any(sl is None for sl in self._slices):
            self._slices = None
        self._upper, self._lower = upper, lower
        runs = plant.shell.shape[1]
        self._diff = np.empty((n + 2, runs))
        self._out = np.empty((self.matrix.shape[0], runs))
        self._plant = plant
        self._views = {}

    def _operands(self, plant: _Plant):
        """The four slices of ``plant.shell`` to subtract, made once per buffer."""
        views = self._views.get(plant.parity) if plant.parity is not None else None
        if views is None:
            shell = plant.shell
            views = tuple(shell[sl] for sl in self._slices)
            if plant.parity is not None:
                self._views[plant.parity] = views
        return views

    def evaluate(self, plant: _Plant, with_correction: bool):
        """``(y_true (n_st, n_runs) [m], control (n_control, n_runs) or None)``: the
        control rows are the correction ``K e`` [K], then ``K_i e`` [K/s] if any."""
        if plant is not self._plant:
            self._bind(plant)
        d, n = self._diff, self.n
        if self._slices is not None:
            zu, zl, eu, el = self._operands(plant)
            np.subtract(zu, zl, out=d[:n])
            np.subtract(eu, el, out=d[n:])
        else:
            shell = plant.shell
            np.subtract(shell[self._upper], shell[self._lower], out=d)
        nc = self.n_control
        if not with_correction:
            y = self._out[nc:]
            np.matmul(self.true_matrix, d, out=y)
            return y, None
        np.matmul(self.matrix, d, out=self._out)
        control = self._out[:nc]
        if self.has_offset:
            control += self.offset
        return self._out[nc:], control


def _as_slice(index: np.ndarray) -> slice | None:
    """``index`` as a slice if it is a contiguous increasing range, else None."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return None


class _RunningStats:
    """Per-run extremes and relay closings, updated at every step."""

    def __init__(self, n_stations: int, n_zones: int, runs: int):
        self.y_max = np.full((n_stations, runs), -np.inf)
        self.y_min = np.full((n_stations, runs), np.inf)
        self.blanket_max = np.full((n_zones, runs), -np.inf)
        self.relay_operations = ByteCounts((n_zones, runs))  # at most one per zone and sample
        self._closed = np.empty((n_zones, runs), bool)

    def update(self, y_true: np.ndarray, blankets: np.ndarray) -> None:
        np.maximum(self.y_max, y_true, out=self.y_max)
        np.minimum(self.y_min, y_true, out=self.y_min)
        np.maximum(self.blanket_max, blankets, out=self.blanket_max)

    def count_relay_operations(self, cmd: np.ndarray, previous: np.ndarray) -> None:
        self.relay_operations.add(np.greater(cmd, previous, out=self._closed))

    def summary(self, heater_energy_J, hold_time_s) -> LoopSummary:
        return LoopSummary(
            mid_max_m=self.y_max[-1].copy(),
            mid_min_m=self.y_min[-1].copy(),
            abs_max_m=np.maximum(self.y_max.max(axis=0), -self.y_min.min(axis=0)),
            relay_operations=self.relay_operations.current(),
            blanket_max_K=self.blanket_max.max(axis=0),
            heater_energy_J=np.array(heater_energy_J, copy=True),
            hold_time_s=hold_time_s,
        )


def _switch_conditions(model, params, change: ConditionsChange, runs: int) -> ThermalModel:
    if len(change.conditions) != runs:
        raise ValueError(
            f"ConditionsChange at step {change.step} has {len(change.conditions)} conditions "
            f"for {runs} runs"
        )
    return ThermalModel(params, list(change.conditions), gemm_groups=model.gemm_groups)


def _allocate(n_rec, lay, n, runs) -> dict:
    nodes = lay.nodes_per_half
    return dict(
        time_s=np.zeros(n_rec),
        shell_K=np.zeros((n_rec, 2 * nodes, runs)),
        blanket_K=np.zeros((n_rec, 2 * n, runs)),
        rotor_K=np.zeros((n_rec, runs)),
        deflection_m=np.zeros((n_rec, n + 1, runs)),
        deflection_estimate_m=np.zeros((n_rec, n, runs)),
        heater_command=np.zeros((n_rec, 2 * n, runs), bool),
        heater_on=np.zeros((n_rec, 2 * n, runs), bool),
        references_K=np.zeros((n_rec, 2 * n, runs)),
        heater_energy_J=np.zeros((n_rec, runs)),
        loss_energy_J=np.zeros((n_rec, runs)),
    )


def _record(rec, i, t, x, lay, y_true, y_est, cmd, on, refs):
    rec["time_s"][i] = t
    rec["shell_K"][i] = x[lay.shell]
    rec["blanket_K"][i] = x[lay.blankets]
    rec["rotor_K"][i] = x[lay.rotor]
    rec["deflection_m"][i] = y_true
    rec["deflection_estimate_m"][i] = y_est
    rec["heater_command"][i] = cmd
    rec["heater_on"][i] = on > 0.5
    rec["references_K"][i] = refs
    rec["heater_energy_J"][i] = x[lay.heater_energy]
    rec["loss_energy_J"][i] = x[lay.loss_energy]


def uncontrolled_peak_m(params: ShellParameters, profile: HotShutdownProfile,
                        duration_s: float = 300 * 3600.0, dt_s: float = 60.0) -> float:
    """Peak |deflection| of the nominal uncontrolled cooldown: the normaliser [m]."""
    summary, _ = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                          duration_s=duration_s, dt_s=dt_s)
    return float(summary.abs_max_m[0])


__all__ = [
    "ConditionsChange",
    "LoopSummary",
    "PlantConditions",
    "Trajectory",
    "simulate",
    "uncontrolled_peak_m",
]
