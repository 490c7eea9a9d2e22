"""The named controllers: the paper's cascade (``paper``) and the robust design
(``robust``, :data:`ROBUST_DESIGN`, chosen by ``python -m orchestration.analysis.design``),
with the integral-gain structures that study compares and the blanket limits.
:func:`controller_preset` gives either by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..deflection import DeflectionModel
from ..parameters import ShellParameters
from ..units import celsius_to_kelvin
from ..validation import check_range
from .parameters import ControllerParameters, default_natural_profile

#: Blanket rating [K]: 1000 degC, the service limit taken for ceramic-bead (flexible
#: ceramic pad) heaters with Ni80Cr20 wire, below the wire's own 1200 degC limit in air.
BLANKET_RATING_K = celsius_to_kelvin(1000.0)
#: Cutout setting of the robust design [K]: the rating less the ~113 K that one 60 s
#: sample of 34 kW can add to an 18 kJ/K blanket before the cutout can act (an air gap
#: stops its heat from leaving), rounded down to 850 degC.
ROBUST_BLANKET_LIMIT_K = celsius_to_kelvin(850.0)


def _diagonal(rate: float, sensitivity: np.ndarray) -> np.ndarray:
    """Each station integrates its own deflection error."""
    return rate * np.eye(sensitivity.shape[0])


def _modal(rank: int):
    def gains(rate: float, sensitivity: np.ndarray) -> np.ndarray:
        u, sv, vt = np.linalg.svd(sensitivity)
        inverse = sum(np.outer(vt[m], u[:, m]) / sv[m] for m in range(rank))
        return rate * sv[0] * inverse

    gains.__doc__ = (f"The {rank} strongest modes of S inverted (truncated SVD), scaled so "
                     "the dominant mode integrates as fast as the diagonal design.")
    return gains


def _tikhonov(weight: float):
    def gains(rate: float, sensitivity: np.ndarray) -> np.ndarray:
        sv0 = np.linalg.svd(sensitivity, compute_uv=False)[0]
        n = sensitivity.shape[0]
        reg = sensitivity.T @ sensitivity + (weight * sv0) ** 2 * np.eye(n)
        return rate * sv0 * np.linalg.solve(reg, sensitivity.T)

    gains.__doc__ = (f"A regularised inverse sigma_1 (S^T S + ({weight:g} sigma_1)^2 I)^-1 "
                     "S^T: every mode, those weaker than the regularisation damped.")
    return gains


def _midspan_weighted(exponent: float, weight: float = 0.2):
    def gains(rate: float, sensitivity: np.ndarray) -> np.ndarray:
        n = sensitivity.shape[0]
        xi = np.arange(1, n + 1) / (n + 1)  # station positions / span
        # a station's deflection error counts by its position's leverage on the mid-span
        # deflection (a simply supported beam: curvature at x moves the mid-span by a
        # weight proportional to min(x, L - x)), to the power ``exponent``
        leverage = np.minimum(xi, 1.0 - xi) ** exponent
        w = np.diag(leverage / leverage.max())
        sv0 = np.linalg.svd(sensitivity, compute_uv=False)[0]
        reg = sensitivity.T @ w @ sensitivity + (weight * sv0) ** 2 * np.eye(n)
        return rate * sv0 * np.linalg.solve(reg, sensitivity.T @ w)

    gains.__doc__ = (f"A regularised inverse weighted towards the mid-span: sigma_1 (S^T W S "
                     f"+ ({weight:g} sigma_1)^2 I)^-1 S^T W, W the stations' leverage on the "
                     f"mid-span deflection to the power {exponent:g}.")
    return gains


#: Structures of the integral gain matrix K_i the design study compares (registry:
#: name -> function of (rate [K/(m s)], station sensitivity S [m/K])).
INTEGRAL_STRUCTURES = {
    "diagonal": _diagonal,
    "modal-1": _modal(1),
    "modal-2": _modal(2),
    "tikhonov-0.05": _tikhonov(0.05),
    "tikhonov-0.2": _tikhonov(0.2),
    "tikhonov-0.5": _tikhonov(0.5),
    "midspan-1": _midspan_weighted(1.0),
    "midspan-2": _midspan_weighted(2.0),
    "midspan-4": _midspan_weighted(4.0),
}


@dataclass(frozen=True)
class RobustDesign:
    """The choices of the ``robust`` controller, from ``python -m orchestration.analysis.design``
    (``docs/controller-design.md`` shows the study that picked them).

    Parameters
    ----------
    structure : str
        Key of :data:`INTEGRAL_STRUCTURES`.
    integral_rate_K_per_mm_h : float
        Integral rate k_i [K/(mm h)] (the diagonal design's gain per station).
    hysteresis_K : float
        Relay band [K].
    proportional_K_per_mm : float
        Diagonal proportional gain [K/mm] (the paper's 50).
    prediction_gain : float
        How much of the blankets' heat the proportional part counts
        (:attr:`ControllerParameters.prediction_gain`) [-].
    allocation_rate_per_h : float
        Integral rate of the outer loop on the mid-span under lost authority
        (:attr:`ControllerParameters.allocation_rate_per_s`) [1/h].
    allocation_proportional : float
        Its proportional gain (:attr:`ControllerParameters.allocation_proportional`) [-].
    allocation_station_weight : float
        Its weight of each zone station's error beside the mid-span's
        (:attr:`ControllerParameters.allocation_station_weight`) [-].
    allocation_prediction_gain : float
        How much of the blankets' heat its proportional part counts
        (:attr:`ControllerParameters.allocation_prediction_gain`) [-].
    allocation_min_zones_out : int
        The zones out at which it takes over
        (:attr:`ControllerParameters.allocation_min_zones_out`) [-].
    """

    structure: str = "midspan-4"
    integral_rate_K_per_mm_h: float = 1000.0
    hysteresis_K: float = 2.0
    proportional_K_per_mm: float = 100.0
    prediction_gain: float = 1.0
    allocation_rate_per_h: float = 0.0
    allocation_proportional: float = 0.0
    allocation_station_weight: float = 0.0
    allocation_prediction_gain: float = 1.0
    allocation_min_zones_out: int = 1

    def __post_init__(self):
        if self.structure not in INTEGRAL_STRUCTURES:
            raise ValueError(f"structure = {self.structure!r} is unknown: valid structures "
                             f"are {', '.join(INTEGRAL_STRUCTURES)}")
        check_range("integral_rate_K_per_mm_h", self.integral_rate_K_per_mm_h, 0.0, 1e5)
        check_range("hysteresis_K", self.hysteresis_K, 0.0, 100.0)
        check_range("proportional_K_per_mm", self.proportional_K_per_mm, 0.0, 1e5)
        check_range("prediction_gain", self.prediction_gain,
                    *ControllerParameters.RANGES["prediction_gain"])
        check_range("allocation_rate_per_h", self.allocation_rate_per_h, 0.0, 3600.0)
        check_range("allocation_proportional", self.allocation_proportional,
                    *ControllerParameters.RANGES["allocation_proportional"])
        check_range("allocation_station_weight", self.allocation_station_weight,
                    *ControllerParameters.RANGES["allocation_station_weight"])
        check_range("allocation_prediction_gain", self.allocation_prediction_gain,
                    *ControllerParameters.RANGES["allocation_prediction_gain"])

    def parameters(self, params: ShellParameters | None = None, **overrides
                   ) -> ControllerParameters:
        """The controller for the plant ``params`` (its station sensitivity).

        Parameters
        ----------
        params : ShellParameters, optional
            The plant (default ``d11``).
        **overrides
            Fields of :class:`ControllerParameters` that replace the design's.
        """
        params = params or ShellParameters()
        n = params.n_zones_per_half
        sensitivity = DeflectionModel(params).station_sensitivity(n)
        rate = self.integral_rate_K_per_mm_h * 1e3 / 3600.0  # K/(mm h) -> K/(m s)
        ki = INTEGRAL_STRUCTURES[self.structure](rate, sensitivity)
        fields = _plant_fields(params) | dict(
            hysteresis_K=self.hysteresis_K,
            gain_K_per_m=tuple((self.proportional_K_per_mm * 1e3 * np.eye(n)).ravel()),
            integral_gain_K_per_m_s=tuple(ki.ravel()),
            accommodation=True,
            isolation=True,
            blanket_limit_K=ROBUST_BLANKET_LIMIT_K,
            sensor_check=True,
            observer_disturbance_K=ROBUST_OBSERVER_DISTURBANCE_K,
            jump_threshold_K=ROBUST_JUMP_THRESHOLDS_K,
            blanket_check_K=ROBUST_BLANKET_CHECK_K,
            supervisor_zones=ROBUST_SUPERVISOR_ZONES,
            blanket_proof_s=ROBUST_BLANKET_PROOF_S,
            prediction_gain=self.prediction_gain,
            allocation_rate_per_s=self.allocation_rate_per_h / 3600.0,
            allocation_proportional=self.allocation_proportional,
            allocation_station_weight=self.allocation_station_weight,
            allocation_prediction_gain=self.allocation_prediction_gain,
            allocation_min_zones_out=self.allocation_min_zones_out,
            latency_compensation=True,
            end_cell_inference=True,
        )
        return ControllerParameters(**(fields | overrides))


#: Process noise of the robust controller's observer disturbances [K per sample]
#: (``python -m orchestration.analysis.sensors observer`` compares 0, 0.001 and 0.003
#: on the thermocouple rows of campaigns/sensors.toml; docs/sensors.md).
ROBUST_OBSERVER_DISTURBANCE_K = 0.001
#: Threshold of the robust controller's relaxed-blanket test [K]: a relaxed blanket
#: off what its zone thermocouple predicts by more flags that thermocouple (a drift).
#: ``python -m orchestration.analysis.sensors thresholds`` derives it beside the jump
#: thresholds: 1.5 x the largest mismatch over the nominal cooldown under component
#: variability and the campaign's plant-fault rows, rounded up to 0.1 K (docs/sensors.md).
ROBUST_BLANKET_CHECK_K = 1.3
#: Zones flagged at once by the relaxed-blanket test on steps at which the robust
#: controller's supervisor has the shares learnt anew (and, again within the watch,
#: latches its safe mode) [-]: the campaigns admit pairs of thermocouple faults, so three
#: zones whose blankets stepped against their elements at once are beyond any fault the
#: study takes for a sensor's (a lost insulation mid-run, docs/sensors.md).
ROBUST_SUPERVISOR_ZONES = 3
#: The robust controller's proof interval (``ControllerParameters.blanket_proof_s``) [s]:
#: a zone whose heater has drawn this long since its blanket last read relaxed has it
#: held off until it does. Through noisy transmitters a blanket reads relaxed only
#: 15 min into a rest, and a half's insulation lost mid-run left the relaxed blankets
#: unread so long that the supervisor saw the steps late or never (docs/sensors.md,
#: "Proof tests": the designed experiment, 1 h of heating against 15 min and 30 min).
ROBUST_BLANKET_PROOF_S = 3600.0
#: Jump thresholds of the robust controller's thermocouple check, zone 1 first [K]:
#: 1.5 x the largest change of a thermocouple's residual between two samples, over its
#: half, in the nominal study under component variability and the heater and plant
#: fault rows of the campaign (one failed heater, one stuck relay, two air gaps, lower
#: losses x6 and x7), rounded up to 0.1 K (``python -m orchestration.analysis.sensors
#: thresholds``, which also checks these numbers). Its level test is off: plant faults
#: (air gaps, lost insulation) move the residuals as far as a drifting thermocouple
#: does (docs/sensors.md).
ROBUST_JUMP_THRESHOLDS_K = (1.3,) * 10 + (0.8,) * 10


def _plant_fields(params: ShellParameters) -> dict:
    """The controller fields that follow from the plant: its stations and natural profile."""
    return dict(n_zones_per_half=params.n_zones_per_half,
                natural_profile_K=default_natural_profile(params))


#: The robust design chosen by the study.
ROBUST_DESIGN = RobustDesign()
#: Controllers selectable by name; the first is the default.
CONTROLLER_NAMES = ("robust", "paper")
DEFAULT_CONTROLLER = CONTROLLER_NAMES[0]


def controller_preset(name: str = DEFAULT_CONTROLLER, params: ShellParameters | None = None,
                      **overrides) -> ControllerParameters:
    """A named controller: ``"paper"`` (the paper's cascade, K = 50 I K/mm, 2 K band, no
    integral, no accommodation) or ``"robust"`` (:data:`ROBUST_DESIGN`).

    Parameters
    ----------
    name : str
        ``"paper"`` or ``"robust"`` (:data:`CONTROLLER_NAMES`).
    params : ShellParameters, optional
        The plant (default ``d11``): its stations and natural profile, and for the
        robust design its station sensitivity.
    **overrides
        Fields that replace the preset's (e.g. ``mode=MODE_INNER``).
    """
    if name == "paper":
        return ControllerParameters(**(_plant_fields(params or ShellParameters()) | overrides))
    if name == "robust":
        return ROBUST_DESIGN.parameters(params, **overrides)
    raise ValueError(f"controller {name!r} is unknown: valid controllers are "
                     f"{', '.join(CONTROLLER_NAMES)}")
