"""FMI 2.0 co-simulation slave of the stringed-beam deflection model (thin wrapper).

Algebraic: each doStep maps the shell temperatures held over the step to the
vertical deflection with :class:`turbineshell.core.DeflectionModel` (a constant
matrix, no solve). Fed with the 20 zone thermocouples it is the controller's
deflection estimator; fed with the plant's true node temperatures (and
``estimate_end_nodes = false``) it is the evaluation model. See
``fmus/deflection/README.md``.
"""

from __future__ import annotations

import numpy as np

from turbineshell.core import DeflectionModel, ShellParameters
from turbineshell.fmu.glue import GuardedSlave
from turbineshell.fmu.interface import ESTIMATOR, N_PER_HALF, register_all


class ShellDeflectionEstimator(GuardedSlave):
    """Vertical shell deflection from top-to-bottom temperature differentials."""

    description = (
        "Stringed-beam vertical deflection of a steam-turbine shell (Geveci, Roark thermal bow), "
        "5 elements, closed form; positive = upward (hogging) = upper half hotter"
    )
    author = "turbineshell"
    version = "0.1.0"
    default_stop_time = 3600.0
    default_step_size = 60.0
    state_built = "_map"  # algebraic: a state is its values; the map follows from them

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = ShellParameters()
        # inputs and outputs as turbineshell.fmu.interface declares them
        vr = register_all(self, ESTIMATOR)
        self.vr_upper, self.vr_lower = vr["T_upper"], vr["T_lower"]
        self.vr_y_station, self.vr_y_mid = vr["y_station"], vr["y_mid"]
        self.vr_dt_element = vr["dT_element"]
        self.vr_estimate_ends = self.add_parameter_boolean(
            "estimate_end_nodes",
            "Ignore inputs T_*_0 and T_*_11 and estimate the end cells from zones 1, 10, 11, 20",
            True,
        )
        self.vr_span = self.add_parameter_real(
            "span_m", "Bearing-to-bearing beam span L [m]", p.span_m, 0.1, 100.0
        )
        self.vr_depth = self.add_parameter_real(
            "beam_depth_m", "Effective beam depth t_b (pi D / 4) [m]", p.beam_depth_m, 0.01, 20.0
        )
        self.vr_gamma = self.add_parameter_real(
            "thermal_expansion_per_K", "Linear thermal expansion coefficient gamma [1/K]",
            p.thermal_expansion_per_K, 0.0, 1e-4,
        )
        self._map: np.ndarray | None = None

    def initialize(self):
        v = self.values
        params = ShellParameters(
            span_m=float(v[self.vr_span]),
            beam_depth_m=float(v[self.vr_depth]),
            thermal_expansion_per_K=float(v[self.vr_gamma]),
        )
        model = DeflectionModel(params)
        # One linear map from the 24 inputs (upper nodes, then lower) to all outputs:
        # differential dT = U - L, ends optionally replaced by their neighbours
        # (the core's nodes_from_zones applied to the identity).
        select = np.eye(2 * (N_PER_HALF + 2))
        if v[self.vr_estimate_ends]:
            zones = np.concatenate([select[1:N_PER_HALF + 1], select[N_PER_HALF + 3:-1]])
            up, lo = DeflectionModel.nodes_from_zones(zones, N_PER_HALF)
        else:
            up, lo = select[:N_PER_HALF + 2], select[N_PER_HALF + 2:]
        difference = up - lo
        self._map = np.vstack([model.node_map @ difference, model.weights @ difference])
        self._inputs = slice(self.vr_upper.start, self.vr_lower.stop)
        self._outputs = slice(self.vr_y_station.start, self.vr_dt_element.stop)
        self._evaluate()

    def step(self, current_time, step_size):
        self._evaluate()
        return True

    def _evaluate(self):
        v = self.values
        v[self._outputs] = self._map @ v[self._inputs]


