"""FMI 2.0 co-simulation slave of the cascaded shell-deflection controller (thin wrapper).

Inputs: the 20 zone thermocouples, the estimated deflection at the 10 zone
stations (from the deflection FMU fed with the same thermocouples), the 20
heater power feedbacks, the 20 blanket thermocouples (over-temperature
cutout) and the 4 end-cell thermocouples (read with ``end_cell_thermocouples``).
Outputs: the 20 relay commands, held between samples, the 20 isolation-contactor
commands, the latched heater faults and thermocouple faults
with their detection times, and the zone temperatures the relays used (the
observer's estimate in place of a suspect thermocouple). The parameters default
to the ``robust`` design; the paper's controller is one parameter set away
(``orchestration.case.study.controller_fmu_parameters``).
The control law is :mod:`turbineshell.core.controller`; see
``fmus/controller/README.md``.
"""

from __future__ import annotations

import math

import numpy as np

from turbineshell.core.controller import (
    MODE_OFF,
    CascadedController,
    ControllerParameters,
    zone_references,
)
from turbineshell.core.observer import ThermocoupleCheck
from turbineshell.fmu.dataclass_params import read_scalar_fields
from turbineshell.fmu.descriptions import model_description, register_all
from turbineshell.fmu.glue import GuardedSlave
from turbineshell.fmu.interface import CONTROLLER, FIXED_DURING_RUN, N_PER_HALF, N_ZONES

#: The most controller sample periods one communication step may span (the observer
#: predicts once per period: this bounds the work of one doStep to well under a second).
MAX_SAMPLES_PER_STEP = 20_000

#: This FMU's model description (turbineshell.fmu.descriptions): every variable it registers,
#: its inputs starting from the nominal hot shutdown
#: (:func:`turbineshell.fmu.interface.hot_shutdown_inputs`), its parameters from the
#: robust design.
MODEL = model_description("controller")


class CascadedShellController(GuardedSlave):
    """Relay per zone (inner loop) with deflection feedback through a gain matrix K."""

    description = MODEL.description
    author = MODEL.author
    version = MODEL.version
    default_stop_time = float(MODEL.defaultExperiment.stopTime)
    default_step_size = float(MODEL.defaultExperiment.stepSize)
    # FMU state: what changes during a run; the controller is rebuilt from the values
    # with the tunable parameters last applied (``_applied``).
    state_built = "ctrl"
    state_leaves = (
        "_seen", "_applied", "_tunables_dirty", "_next_sample", "_reset_pending",
        *(f"ctrl.{f}" for f in CascadedController.STATE_FIELDS),
        *(f"ctrl.check.{f}" for f in ThermocoupleCheck.STATE_FIELDS),
    )
    state_nonfinite = frozenset({
        "_seen", "ctrl.cooled_to", "ctrl.base", "ctrl.detection_time_s",
        "ctrl.previous_reading_K", "ctrl.blanket_before_K",
        "ctrl.check.previous_K", "ctrl.check.detection_time_s", "ctrl.check._last_time_s",
        "ctrl.check.blanket_before_K",  # NaN before the first sample, as previous_K
        "ctrl.check.flag_mismatch_K",  # NaN: not flagged by the relaxed-blanket test
        "ctrl.check.safe_time_s",  # NaN: the safe mode never latched
        "ctrl.check.relearnt_time_s",  # NaN: the shares never learnt anew
    })

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # every variable of the model description (turbineshell.fmu.descriptions), in
        # value-reference order: inputs first (they have the lowest value references, see
        # _mark_if_tunable), then outputs, then the parameters, the tunable ones
        # contiguous from mode to flatline_samples
        vr = register_all(self, "controller")
        self.vr_t_zone, self.vr_y_est = vr["T_zone"], vr["y_est"]
        self.vr_power, self.vr_t_blanket = vr["P_heater"], vr["T_blanket"]
        self.vr_t_end = vr["T_end"]  # the end-cell thermocouples (end_cell_thermocouples)
        self.vr_t_zone2 = vr["T_zone2"]  # duplex thermocouples' second elements
        self.vr_cmd, self.vr_isolate, self.vr_ref = vr["heater_cmd"], vr["isolate"], vr["T_ref"]
        self.vr_fault, self.vr_fault_kind = vr["heater_fault"], vr["fault_kind"]
        self.vr_fault_time, self.vr_ops = vr["fault_time"], vr["relay_operations"]
        self.vr_tc_fault, self.vr_tc_time = vr["tc_fault"], vr["tc_fault_time"]
        self.vr_element_out = vr["tc_element_out"]
        self.vr_t_used = vr["T_used"]
        self.vr_reset = vr["supervisor_reset"]
        self.vr_safe, self.vr_safe_time = vr["safe_mode"], vr["safe_time"]
        self.vr_relearnt = vr["relearn_time"]
        self.values[self.vr_safe_time] = -1.0
        self.values[self.vr_relearnt] = -1.0
        # outputs before the first step (not in the model description: calculated)
        self.values[self.vr_fault_time] = -1.0
        self.values[self.vr_tc_time] = -1.0
        self.values[self.vr_t_used] = self.values[self.vr_t_zone]
        self.vr_mode = vr["mode"]
        self.vr_scalars = {f: vr[k] for f, k in CONTROLLER.fields("ControllerParameters").items()}
        self.vr_natural, self.vr_desired = vr["natural_profile"], vr["y_desired"]
        self.vr_gain, self.vr_integral = vr["gain"], vr["integral_gain"]
        self.vr_accommodation, self.vr_isolation = vr["accommodation"], vr["isolation"]
        self.vr_latency = vr["latency_compensation"]
        self.vr_threshold, self.vr_jump = vr["tc_threshold"], vr["tc_jump"]
        self.vr_persistence = vr["residual_persistence"]
        self.vr_flatline = vr["flatline_samples"]
        self.vr_min_zones_out = vr["allocation_min_zones_out"]
        self.vr_supervisor = vr["supervisor_zones"]
        self.vr_sensor_check = vr["sensor_check"]
        self.vr_end_cells = vr["end_cell_inference"]
        self.vr_end_thermocouples = vr["end_cell_thermocouples"]
        self.vr_duplex = vr["duplex_thermocouples"]
        self.vr_heater_power = vr["heater_power_W"]
        self.vr_tunables = slice(self.vr_mode, self.vr_flatline + 1)
        self.ctrl: CascadedController | None = None
        self._tunables_dirty = False

    def _state_initialize_values(self, state):
        values = state.arrays["values"].copy()
        applied = state.arrays.get("_applied")
        if applied is not None and applied.shape == values[self.vr_tunables].shape:
            values[self.vr_tunables] = applied
        return values

    def _parameters(self) -> ControllerParameters:
        v = self.values
        return ControllerParameters(
            n_zones_per_half=N_PER_HALF,
            mode=int(v[self.vr_mode]),
            natural_profile_K=tuple(v[self.vr_natural].tolist()),
            gain_K_per_m=tuple(v[self.vr_gain].tolist()),
            desired_deflection_m=tuple(v[self.vr_desired].tolist()),
            integral_gain_K_per_m_s=tuple(v[self.vr_integral].tolist()),
            accommodation=bool(v[self.vr_accommodation]),
            isolation=bool(v[self.vr_isolation]),
            latency_compensation=bool(v[self.vr_latency]),
            residual_threshold_K=tuple(v[self.vr_threshold].tolist()),
            jump_threshold_K=tuple(v[self.vr_jump].tolist()),
            residual_persistence=int(v[self.vr_persistence]),
            flatline_samples=int(v[self.vr_flatline]),
            allocation_min_zones_out=int(v[self.vr_min_zones_out]),
            supervisor_zones=int(v[self.vr_supervisor]),
            sensor_check=bool(v[self.vr_sensor_check]),
            end_cell_inference=bool(v[self.vr_end_cells]),
            end_cell_thermocouples=bool(v[self.vr_end_thermocouples]),
            duplex_thermocouples=bool(v[self.vr_duplex]),
            **read_scalar_fields(self, self.vr_scalars),
        )

    def initialize(self):
        cp = self._parameters()
        self.ctrl = CascadedController(cp)
        self._seen = self.values[self.vr_tunables].copy()
        self._applied = self._seen.copy()  # the tunables self.ctrl runs with
        self._tunables_dirty = False
        self._period = cp.sample_period_s
        self._next_sample = 0
        self._reset_pending = False  # a supervisor_reset seen since the last sample
        self.values[self.vr_ref] = self._preview_references(cp)

    def _preview_references(self, cp: ControllerParameters) -> np.ndarray:
        """References the first sample would use with the current inputs [K] (the output
        before any step; the controller state is not touched)."""
        if cp.mode == MODE_OFF:
            return np.full(N_ZONES, cp.reference_min_K)
        t = self.values[self.vr_t_zone]
        cooler = np.minimum(t[:N_PER_HALF], t[N_PER_HALF:])[:, None]
        return zone_references(cp, cooler, self.values[self.vr_y_est][:, None])[:, 0]

    def set_real(self, vrs, values):
        super().set_real(vrs, values)
        self._mark_if_tunable(vrs)

    def set_integer(self, vrs, values):
        super().set_integer(vrs, values)
        self._mark_if_tunable(vrs)

    def set_boolean(self, vrs, values):
        super().set_boolean(vrs, values)
        self._mark_if_tunable(vrs)

    def _mark_if_tunable(self, vrs):
        # inputs have the lowest value references, parameters follow
        if vrs and max(vrs) >= self.vr_tunables.start:
            self._tunables_dirty = True

    def step(self, current_time, step_size):
        v = self.values
        if self._tunables_dirty and not np.array_equal(v[self.vr_tunables], self._seen):
            self._tunables_dirty = False
            self._seen = v[self.vr_tunables].copy()
            try:  # a tunable parameter changed: re-validate, keep the relay states
                cp = self._parameters()
            except ValueError as err:
                self._seen[:] = np.nan  # keep refusing until corrected
                self._tunables_dirty = True
                self.log_error(f"doStep(t={current_time:g}) refused: {err}")
                return False
            fixed = [name for name in FIXED_DURING_RUN
                     if getattr(cp, name) != getattr(self.ctrl.cp, name)]
            if fixed:
                self._seen[:] = np.nan
                self._tunables_dirty = True
                self.log_error(f"doStep(t={current_time:g}) refused: {', '.join(fixed)} "
                               "cannot change during a run (the sample clock and the "
                               "observer are set up at initialisation)")
                return False
            self.ctrl.retune(cp)
            self._applied = self._seen.copy()
        # bounded work per call: the observer predicts once per sample period since its
        # last sample (a restored state may put that far back)
        check = self.ctrl.check
        last = check._last_time_s if check is not None else math.nan
        span = max(step_size, current_time - last if math.isfinite(last) else 0.0)
        if span > MAX_SAMPLES_PER_STEP * self._period:
            self.log_error(f"doStep(t={current_time:g}) refused: it would cover {span:g} s "
                           f"(step {step_size:g} s), more than {MAX_SAMPLES_PER_STEP} sample "
                           f"periods of {self._period:g} s")
            return False
        # Sample at the first communication point at or after each sample instant;
        # integer sample counting, so no drift over long runs.
        index = math.floor(current_time / self._period + 1e-9)
        # the explicit reset of the safe mode, held until the next sample acts on it
        self._reset_pending = bool(self._reset_pending or v[self.vr_reset])
        if index >= self._next_sample:
            self._next_sample = index + 1
            ctrl = self.ctrl
            if self._reset_pending:
                self._reset_pending = False
                ctrl.reset_supervisor(current_time)
            drawing = v[self.vr_power] > ctrl.cp.feedback_fraction * v[self.vr_heater_power]
            cmd = ctrl.execute(v[self.vr_t_zone][:, None], v[self.vr_y_est][:, None],
                               drawing=drawing[:, None],
                               t_blanket_K=v[self.vr_t_blanket][:, None],
                               t_end_K=v[self.vr_t_end][:, None],
                               time_s=current_time,
                               t_zone2_K=v[self.vr_t_zone2][:, None])[:, 0]
            heater_fault = ctrl.fault_kind[:, 0] != 0
            v[self.vr_fault] = heater_fault
            v[self.vr_fault_kind] = ctrl.fault_kind[:, 0]
            v[self.vr_fault_time] = np.where(heater_fault, ctrl.detection_time_s[:, 0], -1.0)
            v[self.vr_isolate] = ctrl.isolate[:, 0]
            v[self.vr_tc_fault] = ctrl.sensor_flagged[:, 0]
            v[self.vr_tc_time] = np.nan_to_num(ctrl.sensor_detection_time_s[:, 0], nan=-1.0)
            v[self.vr_element_out] = ctrl.element_out[:, 0]
            v[self.vr_t_used] = ctrl.readings_used_K[:, 0]
            v[self.vr_safe] = ctrl.safe_mode[0, 0]
            safe_time = ctrl.safe_time_s[0, 0]
            v[self.vr_safe_time] = safe_time if math.isfinite(safe_time) else -1.0
            relearnt = ctrl.relearnt_time_s[0, 0]
            v[self.vr_relearnt] = relearnt if math.isfinite(relearnt) else -1.0
            v[self.vr_cmd] = cmd
            v[self.vr_ref] = self.ctrl.references[:, 0]
            v[self.vr_ops] = ctrl.closings[:, 0]  # counted in the sample
        return True
