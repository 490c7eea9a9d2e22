"""FMI 2.0 co-simulation slave of the shell thermal plant (thin wrapper of the core).

Inputs are the 20 heater commands; the slave applies the fault parameters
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
from turbineshell.fmu.dataclass_params import read_scalar_fields, register_scalar_fields
from turbineshell.fmu.glue import GuardedSlave
from turbineshell.fmu.interface import N_PER_HALF, N_ZONES, NODES, zone_vector


class TurbineShellPlant(GuardedSlave):
    """Two-half steam-turbine shell with 20 heating blankets and a lumped rotor."""

    description = (
        "Steam-turbine HP-IP shell thermal plant (Geveci): two finite-difference shell halves "
        "with Neumann ends, 20 blankets with binary heaters and contact resistance, lumped rotor"
    )
    author = "turbineshell"
    version = "0.1.0"
    default_stop_time = 300 * 3600.0
    default_step_size = 60.0
    # FMU state: what changes during a run; the model is rebuilt from the values
    # with the conditions last applied (``_conditions_seen``).
    state_built = "model"
    state_leaves = ("x", "_power", "_t_blanket_max", "_conditions_dirty", "_conditions_seen")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        add = self
        self.vr_cmd = zone_vector(
            self, add.add_input_boolean, "heater_cmd",
            "Heater relay command of {zone}, true = on [-]", False,
        )
        self.vr_isolate = zone_vector(
            self, add.add_input_boolean, "isolate",
            "Isolation contactor of {zone} commanded open, true = heater de-energised "
            "whatever its relay (acts only with isolation_contactors) [-]", False,
        )
        # Outputs copied straight from the state vector come first and contiguous,
        # so one gather per step fills them all (see _rebuild's _state_index).
        self.vr_t_zone = zone_vector(
            self, add.add_output_real, "T_zone",
            "Thermocouple (shell element) temperature of {zone} [K]",
        )
        self.vr_t_blanket = zone_vector(
            self, add.add_output_real, "T_blanket",
            "Blanket temperature of {zone} [K]",
        )
        self.vr_t_upper = add.add_vector(
            add.add_output_real, [f"T_upper_{j}" for j in NODES],
            [f"Upper shell node {j} temperature (0 and 11: unheated end half-cells) [K]"
             for j in NODES],
        )
        self.vr_t_lower = add.add_vector(
            add.add_output_real, [f"T_lower_{j}" for j in NODES],
            [f"Lower shell node {j} temperature (0 and 11: unheated end half-cells) [K]"
             for j in NODES],
        )
        self.vr_t_rotor = add.add_output_real("T_rotor", "Lumped rotor temperature [K]")
        self.vr_energy = add.add_vector(
            add.add_output_real, ["E_heater", "E_loss"],
            ["Heater energy delivered since t = 0 [J]", "Heat lost to ambient since t = 0 [J]"],
        )
        self.vr_state_outputs = slice(self.vr_t_zone.start, self.vr_energy.stop)
        self.vr_power = zone_vector(
            self, add.add_output_real, "P_heater",
            "Heater power feedback of {zone} over the last step [W]",
        )
        self.vr_stored = add.add_output_real(
            "E_stored", "Sensible heat of shell, blankets and rotor relative to 0 K [J]"
        )
        self.vr_t_blanket_max = add.add_output_real(
            "T_blanket_max", "Highest blanket temperature reached since t = 0 [K]"
        )

        # Fault and variability parameters: tunable, so a master can apply them mid-run.
        def flag(n, d):
            return add.add_parameter_boolean(n, d, False, tunable=True)

        def factor(lo, hi):
            return lambda n, d: add.add_parameter_real(n, d, 1.0, lo, hi, tunable=True)

        self.vr_failed = zone_vector(
            self, flag, "heater_failed",
            "Heater of {zone} failed open: no power whatever the command [-]",
        )
        self.vr_stuck = zone_vector(
            self, flag, "heater_stuck_on",
            "Relay of {zone} stuck closed: full power whatever the command [-]",
        )
        self.vr_contact = zone_vector(
            self, factor(*PlantConditions.CONTACT_RANGE), "contact_resistance_factor",
            "Contact-resistance multiplier of {zone}, 20 = out-of-spec air gap [-]",
        )
        lo, hi = PlantConditions.FACTOR_RANGE
        self.vr_amb_loss = zone_vector(
            self, factor(lo, hi), "ambient_loss_factor",
            "Multiplier of the blanket loss conductance of {zone} [-]",
        )
        self.vr_scalar_factors = add.add_vector(
            lambda n, d: add.add_parameter_real(n, d, 1.0, lo, hi, tunable=True),
            list(PlantConditions.scalar_factor_names()),
            ["Multiplier of all heat losses of the lower half (paper: x6, x7) [-]",
             "Multiplier of all heat losses of the upper half [-]",
             "Multiplier of the shell-to-rotor conductances [-]",
             "Multiplier of the upper-to-lower conductances [-]",
             "Multiplier of the axial conduction of both halves [-]"],
        )
        self.vr_conditions = slice(self.vr_failed.start, self.vr_scalar_factors.stop)

        # Nominal physics and initial state: fixed, validated by the core dataclasses.
        self.vr_shell = register_scalar_fields(self, ShellParameters())
        self.vr_contactors = add.add_parameter_boolean(
            "isolation_contactors", "One isolation contactor in series with each zone's "
            "relay, opened by the isolate_Z inputs; false: the paper's hardware [-]",
            ShellParameters().isolation_contactors)
        self.vr_lower_profile = add.add_vector(
            lambda n, d, v: add.add_parameter_real(n, d, v, 0.0, 1e3),
            [f"lower_loss_profile_{j}" for j in range(1, N_PER_HALF + 1)],
            [f"Lower-half loss conductance at station {j} as a multiple of the upper one [-]"
             for j in range(1, N_PER_HALF + 1)],
            0.0,
        )
        # add_vector gives every entry one start value; the XML start values are
        # read from self.values when the model description is written.
        self.values[self.vr_lower_profile] = ShellParameters().lower_loss_profile
        self.vr_initial = register_scalar_fields(
            self, HotShutdownProfile(), prefix="initial_", differences={"lower_excess_K"}
        )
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
        profile = HotShutdownProfile(**{
            name[len("initial_"):] if name.startswith("initial_") else name: value
            for name, value in read_scalar_fields(self, self.vr_initial).items()
        })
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
            np.arange(lay.upper.start, lay.lower.stop),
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
