"""FMI 2.0 co-simulation slave of the shell thermal plant (thin wrapper of the core).

Inputs are the 20 heater commands (and the isolation contactors); the outputs include
the four end-cell thermocouples ``T_end_1..4`` (the controller's hardware option
``end_cell_thermocouples``). The slave applies the fault parameters
(failed / stuck-on heaters), advances :class:`turbineshell.core.ThermalModel`
by one exact zero-order-hold step and copies the outputs out. See
``fmus/plant/README.md`` for the interface table and conventions.
"""

from __future__ import annotations

import numpy as np

from turbineshell.core import (
    HotShutdownProfile,
    PlantConditions,
    ShellParameters,
    ThermalModel,
    rules,
)
from turbineshell.fmu.dataclass_params import read_scalar_fields
from turbineshell.fmu.descriptions import model_description, register_all
from turbineshell.fmu.glue import GuardedSlave
from turbineshell.fmu.interface import N_PER_HALF, N_ZONES, PLANT

#: This FMU's model description (turbineshell.fmu.descriptions): every variable it registers.
MODEL = model_description("plant")


class TurbineShellPlant(GuardedSlave):
    """Two-half steam-turbine shell with 20 heating blankets and a lumped rotor."""

    description = MODEL.description
    author = MODEL.author
    version = MODEL.version
    default_stop_time = float(MODEL.defaultExperiment.stopTime)
    default_step_size = float(MODEL.defaultExperiment.stepSize)
    # FMU state: what changes during a run; the model is rebuilt from the values
    # with the conditions last applied (``_conditions_seen``).
    state_built = "model"
    state_leaves = ("x", "_power", "_t_blanket_max", "_conditions_dirty", "_conditions_seen")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # Every variable of the model description (turbineshell.fmu.descriptions), in
        # value-reference order: heater commands first, see set_boolean; the outputs
        # copied straight from the state vector first and contiguous, so one gather per
        # step fills them all, see _rebuild's _state_index.
        vr = register_all(self, "plant")
        self.vr_cmd, self.vr_isolate = vr["heater_cmd"], vr["isolate"]
        self.vr_t_zone, self.vr_t_blanket = vr["T_zone"], vr["T_blanket"]
        self.vr_t_upper, self.vr_t_lower = vr["T_upper"], vr["T_lower"]
        self.vr_t_end = vr["T_end"]  # the end-cell thermocouples (a hardware option)
        self.vr_t_rotor = vr["T_rotor"]
        self.vr_energy = slice(vr["E_heater"], vr["E_loss"] + 1)
        self.vr_state_outputs = slice(self.vr_t_zone.start, self.vr_energy.stop)
        self.vr_power, self.vr_stored = vr["P_heater"], vr["E_stored"]
        self.vr_t_blanket_max = vr["blanket_max"]
        # Fault and variability parameters: tunable, so a master can apply them mid-run.
        self.vr_failed, self.vr_stuck = vr["heater_failed"], vr["heater_stuck_on"]
        self.vr_contact, self.vr_amb_loss = (vr["contact_resistance_factor"],
                                             vr["ambient_loss_factor"])
        factors = [vr[name] for name in PlantConditions.scalar_factor_names()]
        self.vr_scalar_factors = slice(factors[0], factors[-1] + 1)
        self.vr_conditions = slice(self.vr_failed.start, self.vr_scalar_factors.stop)

        # Nominal physics and initial state: fixed, validated by the core dataclasses.
        self.vr_shell = {f: vr[k] for f, k in PLANT.fields("ShellParameters").items()}
        self.vr_contactors = vr["isolation_contactors"]
        self.vr_lower_profile = vr["lower_loss_profile"]
        self.vr_initial = {f: vr[k] for f, k in PLANT.fields("HotShutdownProfile").items()}
        self.model: ThermalModel | None = None
        self._conditions_dirty = True
        self.x: np.ndarray | None = None

    def _conditions(self) -> PlantConditions:
        v = self.values
        scalars = dict(zip(PlantConditions.scalar_factor_names(),
                           v[self.vr_scalar_factors].tolist(), strict=True))
        return PlantConditions(
            n_zones=N_ZONES,
            heater_failed=tuple(v[self.vr_failed] != 0),
            heater_stuck_on=tuple(v[self.vr_stuck] != 0),
            contact_resistance_factor=tuple(v[self.vr_contact].tolist()),
            ambient_loss_factor=tuple(v[self.vr_amb_loss].tolist()),
            **scalars,
        )

    def initialize(self):
        params = ShellParameters(
            n_zones_per_half=N_PER_HALF,
            lower_loss_profile=tuple(self.values[self.vr_lower_profile].tolist()),
            isolation_contactors=bool(self.values[self.vr_contactors]),
            **read_scalar_fields(self, self.vr_shell),
        )
        profile = HotShutdownProfile(**read_scalar_fields(self, self.vr_initial))
        self.params = params
        self._rebuild()
        self.x = self.model.initial_state(profile)[:, 0]  # one run: 1-D state
        self._power = np.zeros(N_ZONES)
        self._blanket_slice = self.model.layout.blankets
        self._t_blanket_max = float(self.x[self._blanket_slice].max())
        self._write_outputs()

    def _state_initialize_values(self, state):
        values = state.arrays["values"].copy()
        seen = state.arrays.get("_conditions_seen")
        if seen is not None and seen.shape == values[self.vr_conditions].shape:
            values[self.vr_conditions] = seen
        return values

    def _rebuild(self):
        self._conditions_dirty = False
        seen = self.values[self.vr_conditions].copy()
        # the model first: conditions it refuses are not marked as applied
        self.model = ThermalModel(self.params, self._conditions())
        self._conditions_seen = seen
        lay = self.model.layout
        self._working = ~self.model.failed[:, 0]
        self._stuck = self.model.stuck_on[:, 0]
        self._state_index = np.concatenate([
            lay.zone_nodes, np.arange(lay.blankets.start, lay.blankets.stop),
            np.arange(lay.upper.start, lay.lower.stop), lay.end_cells,
            [lay.rotor, lay.heater_energy, lay.loss_energy],
        ])

    def set_real(self, vrs, values):
        super().set_real(vrs, values)
        self._conditions_dirty = True  # cheap flag; step() compares the values

    def set_boolean(self, vrs, values):
        super().set_boolean(vrs, values)
        if vrs and max(vrs) >= self.vr_conditions.start:  # heater commands come first
            self._conditions_dirty = True

    def step(self, current_time, step_size):
        if self._conditions_dirty:
            self._conditions_dirty = False
            if not np.array_equal(self.values[self.vr_conditions], self._conditions_seen):
                try:
                    self._rebuild()
                except ValueError as err:
                    self._conditions_dirty = True  # keep refusing until corrected
                    self.log_error(f"doStep(t={current_time:g}) refused: {err}")
                    return False
        # The core's rule, on one run's 1-D masks.
        isolated = (self.values[self.vr_isolate] != 0) & self.params.isolation_contactors
        on = rules.effective_heater(self.values[self.vr_cmd] != 0, self._working,
                                    self._stuck, isolated).astype(float)
        self.x = self.model.step(self.x, on, step_size)
        self._power = on * self.params.heater_power_W
        hottest = self.x[self._blanket_slice].max()
        if hottest > self._t_blanket_max:
            self._t_blanket_max = float(hottest)
        self._write_outputs()
        return True

    def _write_outputs(self):
        v = self.values
        v[self.vr_state_outputs] = self.x[self._state_index]
        v[self.vr_power] = self._power
        v[self.vr_stored] = self.model.stored_energy(self.x)
        v[self.vr_t_blanket_max] = self._t_blanket_max
