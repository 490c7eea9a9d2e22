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
from turbineshell.fmu.descriptions import model_description, register_all
from turbineshell.fmu.glue import GuardedSlave
from turbineshell.fmu.interface import N_PER_HALF

#: This FMU's model description (turbineshell.fmu.descriptions): every variable it registers.
MODEL = model_description("estimator")


class ShellDeflectionEstimator(GuardedSlave):
    """Vertical shell deflection from top-to-bottom temperature differentials."""

    description = MODEL.description
    author = MODEL.author
    version = MODEL.version
    default_stop_time = float(MODEL.defaultExperiment.stopTime)
    default_step_size = float(MODEL.defaultExperiment.stepSize)
    state_built = "_map"  # algebraic: a state is its values; the map follows from them

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # every variable of the model description (turbineshell.fmu.descriptions), in order
        vr = register_all(self, "estimator")
        self.vr_upper, self.vr_lower = vr["T_upper"], vr["T_lower"]
        self.vr_y_station, self.vr_y_mid = vr["y_station"], vr["y_mid"]
        self.vr_dt_element = vr["dT_element"]
        self.vr_estimate_ends = vr["estimate_end_nodes"]
        self.vr_span, self.vr_depth = vr["span_m"], vr["beam_depth_m"]
        self.vr_gamma = vr["thermal_expansion_per_K"]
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


