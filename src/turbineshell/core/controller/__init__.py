"""The cascaded shell-deflection controller (the paper's Section IV), in three parts:

* :mod:`.law`: the control law, :class:`CascadedController` (references, relays,
  integral action, fault accommodation, the thermocouple check) and its functions;
* :mod:`.parameters`: its parameter record :class:`ControllerParameters` with its
  validation, and the modes;
* :mod:`.designs`: the named designs ``paper`` and ``robust``
  (:func:`controller_preset`), the integral-gain structures and the blanket limits.

Every name is re-exported here: ``from turbineshell.core.controller import X``.
"""

from ..sample import FAULT_BLANKET, FAULT_FAILED, FAULT_NONE, FAULT_STUCK
from .designs import (
    BLANKET_RATING_K,
    CONTROLLER_NAMES,
    DEFAULT_CONTROLLER,
    INTEGRAL_STRUCTURES,
    ROBUST_BLANKET_LIMIT_K,
    ROBUST_DESIGN,
    ROBUST_JUMP_THRESHOLDS_K,
    ROBUST_OBSERVER_DISTURBANCE_K,
    RobustDesign,
    controller_preset,
)
from .law import (
    CascadedController,
    hold_reached,
    outer_loop_correction,
    relay_update,
    thermocouple_check,
    zone_references,
)
from .parameters import (
    BLANKET_LIMIT_OFF_K,
    MODE_FULL,
    MODE_INNER,
    MODE_NAMES,
    MODE_OFF,
    ControllerParameters,
    default_natural_profile,
)

__all__ = [
    "BLANKET_LIMIT_OFF_K",
    "BLANKET_RATING_K",
    "CONTROLLER_NAMES",
    "DEFAULT_CONTROLLER",
    "FAULT_BLANKET",
    "FAULT_FAILED",
    "FAULT_NONE",
    "FAULT_STUCK",
    "INTEGRAL_STRUCTURES",
    "MODE_FULL",
    "MODE_INNER",
    "MODE_NAMES",
    "MODE_OFF",
    "ROBUST_BLANKET_LIMIT_K",
    "ROBUST_DESIGN",
    "ROBUST_JUMP_THRESHOLDS_K",
    "ROBUST_OBSERVER_DISTURBANCE_K",
    "CascadedController",
    "ControllerParameters",
    "RobustDesign",
    "controller_preset",
    "default_natural_profile",
    "hold_reached",
    "outer_loop_correction",
    "relay_update",
    "thermocouple_check",
    "zone_references",
]
