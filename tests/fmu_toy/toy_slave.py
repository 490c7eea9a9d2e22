"""Toy GuardedSlave used by tests/test_fmu_glue.py: 20 heated zones with first-order dynamics."""

import numpy as np

from turbineshell.fmu.glue import GuardedSlave

N = 20


class ToySlave(GuardedSlave):
    """dT/dt = (gain q + G (T_amb - T)) / C per zone; deflection = 1e-6 sum(T - T_amb)."""

    description = "Toy 20-zone thermal slave for the FMI glue tests"
    default_stop_time = 100.0
    default_step_size = 1.0

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        zones = range(1, N + 1)
        self.q = self.add_vector(self.add_input_real, [f"q_{i}" for i in zones],
                                 [f"Heater power zone {i} [W]" for i in zones], 0.0, 0.0, 1e5)
        self.T = self.add_vector(self.add_output_real, [f"T_{i}" for i in zones],
                                 [f"Zone {i} temperature [K]" for i in zones], 300.0)
        self.vr_T_amb = self.add_input_real("T_amb", "Ambient temperature [K]", 300.0, 200, 400)
        self.vr_crf = self.add_parameter_real(
            "contact_resistance_factor_7", "Contact resistance factor of zone 7 [-]",
            1.0, 0.01, 100)
        self.vr_C = self.add_parameter_real("C", "Zone heat capacity [J/K]", 1e4, 1.0, 1e9)
        self.vr_G = self.add_parameter_real("G", "Zone loss conductance [W/K]", 10.0, 0.0, 1e6)
        self.vr_gain = self.add_parameter_real("gain", "Heater gain [1]", 1.0, 0.0, 10.0,
                                               tunable=True)
        self.vr_T0 = self.add_parameter_real("T0", "Initial zone temperature [K]", 300.0, 200, 900)
        self.vr_nsub = self.add_parameter_integer("n_substeps", "Euler substeps per step",
                                                  1, 1, 100)
        self.vr_fault = self.add_input_integer("fault_mode", "0 none, 1 raise, 2 NaN output",
                                               0, 0, 2)
        self.vr_enable = self.add_input_boolean("enable", "Heaters enabled", True)
        self.vr_defl = self.add_output_real("deflection", "Shell deflection [m]", 0.0)
        self.vr_count = self.add_output_integer("step_count", "Steps taken", 0)
        self.vr_sat = self.add_output_boolean("saturated", "Any zone above 800 K", False)

    def initialize(self):
        v = self.values
        self.G = np.full(N, v[self.vr_G])
        self.G[6] /= v[self.vr_crf]
        self.n_sub = int(v[self.vr_nsub])
        v[self.T] = v[self.vr_T0]

    def step(self, current_time, step_size):
        v = self.values.tolist()  # Python scalars are cheaper than numpy scalars
        fault = v[self.vr_fault]
        if fault == 1:
            raise RuntimeError("injected fault in step()")
        gain = v[self.vr_gain] if v[self.vr_enable] else 0.0
        T_amb, h = v[self.vr_T_amb], step_size / self.n_sub
        q, T = self.values[self.q] * gain, self.values[self.T]  # views, T updated in place
        for _ in range(self.n_sub):
            T += (h / v[self.vr_C]) * (q + self.G * (T_amb - T))
        if fault == 2:
            T[:] = np.nan
        total = float(T.sum())
        out = self.values
        out[self.vr_defl] = 1e-6 * (total - N * T_amb)
        out[self.vr_count] = v[self.vr_count] + 1
        out[self.vr_sat] = float(T.max()) > 800.0
        return True
