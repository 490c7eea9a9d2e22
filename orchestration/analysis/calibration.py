"""Calibration of the plant to the paper's uncontrolled cooldown (its Figure 2): the study.

Its command line is :mod:`orchestration.analysis.calibrate`.

The plant is fitted to the *uncontrolled* cooldown after a hot shutdown and to
physical plausibility only; the paper's Table 1 is the validation of the
controller and is never a fitting target. Three pieces:

* :func:`uncontrolled_metrics` measures one uncontrolled cooldown (heaters off,
  nominal or under given conditions) at mid-span, normalised by its own peak;
* :class:`CooldownTargets` states the targets with their accepted ranges and
  :meth:`CooldownTargets.check` says which ones a cooldown meets;
* :func:`calibrate` fits chosen free parameters, each within its plausible
  bounds, to the targets with ``scipy.optimize.least_squares``.

:func:`hold_capacity` measures whether the heaters hold the hold references of
the lower zones against a lower-shell loss factor (the paper's x6 held, x7 not),
which is how :data:`ShellParameters.heater_power_W` is sized.

Sign conventions are the project's: deflection positive upward (hogging, upper
half hotter), mid-span is the last deflection output. A **U** is a sag (mid-span
negative: lower half hotter), a **reverse-U** a hog (mid-span positive).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np

from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import MODE_FULL, ControllerParameters
from turbineshell.core.deflection import DeflectionModel
from turbineshell.core.parameters import HotShutdownProfile, PlantConditions, ShellParameters
from turbineshell.core.thermal import StateLayout, ThermalModel, heat_capacities
from turbineshell.core.units import COOLDOWN_S, celsius_to_kelvin
from turbineshell.core.validation import check_range

#: Mean shell metal temperature taken as the end of the natural cooldown [K]:
#: about 150 degC, where turning gear may be stopped (OEM values 100-200 degC).
COOLDOWN_END_K = celsius_to_kelvin(150.0)


@dataclass(frozen=True)
class CooldownMetrics:
    """What one uncontrolled cooldown shows at mid-span (fractions, not %).

    Attributes
    ----------
    peak_m : float
        Peak |deflection| over all stations and times: the normaliser [m].
    first_step : float
        |mid-span deflection| after the first step / peak [-].
    sign_changes : int
        Sign changes of the mid-span deflection (|y| below 1e-3 of the peak ignored) [-].
    smaller_lobe : float
        The smaller of the mid-span's largest hog and largest sag / peak [-].
    peak_to_peak : float
        Mid-span maximum minus minimum / peak [-].
    sag_min : float
        Largest mid-span sag (U) / peak, <= 0 [-].
    hog_max : float
        Largest mid-span hog (reverse-U) / peak, >= 0 [-].
    sag_time_s, hog_time_s, crossing_time_s : float
        Times of the largest sag, the largest hog and the first sign change [s]
        (NaN if there is none).
    cooldown_time_s : float
        Time for the mean shell temperature to fall to :data:`COOLDOWN_END_K` [s]
        (linear interpolation between steps; ``inf`` if not reached).
    mean_shell_start_K, mean_shell_end_K : float
        Heat-capacity-weighted mean shell temperature at t = 0 and at the end [K].
    duration_s : float
        Simulated time [s].
    """

    peak_m: float
    first_step: float
    sign_changes: int
    smaller_lobe: float
    peak_to_peak: float
    sag_min: float
    hog_max: float
    sag_time_s: float
    hog_time_s: float
    crossing_time_s: float
    cooldown_time_s: float
    mean_shell_start_K: float
    mean_shell_end_K: float
    duration_s: float


def uncontrolled_cooldown(
    params: ShellParameters,
    profile: HotShutdownProfile,
    conditions: PlantConditions | None = None,
    duration_s: float = COOLDOWN_S,
    dt_s: float = 60.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heaters-off cooldown by exact steps.

    Returns
    -------
    time_s : ndarray, shape (n_steps + 1,)
    deflection_m : ndarray, shape (n_steps + 1, n + 1)
        Zone stations then mid-span, positive upward [m].
    mean_shell_K : ndarray, shape (n_steps + 1,)
        Heat-capacity-weighted mean shell temperature [K].
    """
    dt_s = check_range("dt_s", dt_s, 1e-3, 1e6)
    n_steps = int(round(check_range("duration_s", duration_s, dt_s, 1e8) / dt_s))
    model = ThermalModel(params, conditions)
    lay = model.layout
    heaters_off = np.zeros(params.n_zones)
    x = model.initial_state(profile)[:, 0]
    shell = np.empty((lay.shell.stop, n_steps + 1))
    shell[:, 0] = x[lay.shell]
    for k in range(1, n_steps + 1):
        x = model.step(x, heaters_off, dt_s)
        shell[:, k] = x[lay.shell]
    deflection = DeflectionModel(params).deflection(shell[lay.upper], shell[lay.lower])
    cap = heat_capacities(params)[lay.shell]
    return np.arange(n_steps + 1) * dt_s, deflection.T, cap @ shell / cap.sum()


def metrics_of(time_s: np.ndarray, deflection_m: np.ndarray,
               mean_shell_K: np.ndarray) -> CooldownMetrics:
    """:class:`CooldownMetrics` of a recorded uncontrolled cooldown."""
    peak = float(np.max(np.abs(deflection_m)))
    if peak == 0.0:
        raise ValueError("the cooldown has no deflection at all: peak |y| = 0")
    mid = deflection_m[:, -1] / peak
    significant = np.flatnonzero(np.abs(mid) >= 1e-3)
    flips = np.flatnonzero(np.diff(np.sign(mid[significant])) != 0)
    crossing = math.nan
    if flips.size:
        crossing = float(time_s[significant[flips[0] + 1]])
    i_sag, i_hog = int(np.argmin(mid)), int(np.argmax(mid))
    sag, hog = min(float(mid[i_sag]), 0.0), max(float(mid[i_hog]), 0.0)
    below = np.flatnonzero(mean_shell_K <= COOLDOWN_END_K)
    if below.size == 0:
        cooldown = math.inf
    elif below[0] == 0:
        cooldown = 0.0
    else:
        i = below[0]
        t0, t1, y0, y1 = time_s[i - 1], time_s[i], mean_shell_K[i - 1], mean_shell_K[i]
        cooldown = float(t0 + (t1 - t0) * (y0 - COOLDOWN_END_K) / (y0 - y1))
    return CooldownMetrics(
        peak_m=peak,
        first_step=float(abs(mid[1])) if mid.size > 1 else 0.0,
        sign_changes=int(flips.size),
        smaller_lobe=min(hog, -sag),
        peak_to_peak=hog - sag,
        sag_min=sag,
        hog_max=hog,
        sag_time_s=float(time_s[i_sag]) if sag < 0 else math.nan,
        hog_time_s=float(time_s[i_hog]) if hog > 0 else math.nan,
        crossing_time_s=crossing,
        cooldown_time_s=cooldown,
        mean_shell_start_K=float(mean_shell_K[0]),
        mean_shell_end_K=float(mean_shell_K[-1]),
        duration_s=float(time_s[-1]),
    )


def uncontrolled_metrics(
    params: ShellParameters,
    profile: HotShutdownProfile,
    conditions: PlantConditions | None = None,
    duration_s: float = COOLDOWN_S,
    dt_s: float = 60.0,
) -> CooldownMetrics:
    """:class:`CooldownMetrics` of the heaters-off cooldown of a plant."""
    return metrics_of(*uncontrolled_cooldown(params, profile, conditions, duration_s, dt_s))


@dataclass(frozen=True)
class CooldownTargets:
    """The paper's uncontrolled cooldown (Figure 2) as targets with accepted ranges.

    Parameters
    ----------
    peak_to_peak : float
        Mid-span peak-to-peak / peak, the fitted value (paper: 1.33) [-].
    peak_to_peak_tolerance : float
        Accepted half-width around it [-].
    smaller_lobe_range : (float, float)
        Accepted smaller lobe / peak [-].
    first_step_max : float
        Largest accepted |mid-span deflection| after the first step / peak [-].
    cooldown_time_s : float
        Fitted time to :data:`COOLDOWN_END_K` [s] (7 days, the middle of the
        5-9 days of natural cooldown of large HP/IP units).
    cooldown_range_s : (float, float)
        Accepted times to :data:`COOLDOWN_END_K` [s] (5 to 9 days).
    """

    peak_to_peak: float = 1.33
    peak_to_peak_tolerance: float = 0.03
    smaller_lobe_range: tuple[float, float] = (0.28, 0.38)
    first_step_max: float = 0.05
    cooldown_time_s: float = 7 * 86400.0
    cooldown_range_s: tuple[float, float] = (5 * 86400.0, 9 * 86400.0)

    def __post_init__(self):
        check_range("peak_to_peak", self.peak_to_peak, 1.0, 2.0)
        check_range("peak_to_peak_tolerance", self.peak_to_peak_tolerance, 0.0, 1.0)
        check_range("first_step_max", self.first_step_max, 0.0, 1.0)
        check_range("cooldown_time_s", self.cooldown_time_s, 3600.0, 1e8)

    def residuals(self, m: CooldownMetrics) -> np.ndarray:
        """Fitted residuals: peak-to-peak in % points, cooldown time in hours."""
        cooldown_h = min(m.cooldown_time_s, 10 * self.cooldown_time_s) / 3600.0
        return np.array([
            100.0 * (m.peak_to_peak - self.peak_to_peak),
            cooldown_h - self.cooldown_time_s / 3600.0,
        ])

    def check(self, m: CooldownMetrics) -> dict[str, bool]:
        """Which targets a cooldown meets, by name."""
        lo, hi = self.smaller_lobe_range
        c_lo, c_hi = self.cooldown_range_s
        return {
            "first step": m.first_step <= self.first_step_max,
            "one sign change, U then reverse-U": m.sign_changes == 1
            and m.sag_time_s < m.hog_time_s,
            "smaller lobe": lo <= m.smaller_lobe <= hi,
            "peak-to-peak": abs(m.peak_to_peak - self.peak_to_peak)
            <= self.peak_to_peak_tolerance,
            "cooldown time": c_lo <= m.cooldown_time_s <= c_hi,
        }


@dataclass(frozen=True)
class FreeParameter:
    """A parameter the calibration may move, with its plausible bounds.

    Parameters
    ----------
    name : str
        Field of :class:`ShellParameters` or of :class:`HotShutdownProfile`.
    lower, upper : float
        Plausible bounds, in the field's own SI unit.
    """

    name: str
    lower: float
    upper: float

    def __post_init__(self):
        if self.name not in _SHELL_FIELDS and self.name not in _PROFILE_FIELDS:
            raise ValueError(
                f"free parameter {self.name!r} is not a field of ShellParameters or "
                f"HotShutdownProfile: allowed {', '.join(sorted(_SHELL_FIELDS | _PROFILE_FIELDS))}"
            )
        if not self.lower < self.upper:
            raise ValueError(
                f"free parameter {self.name}: lower = {self.lower!r} must be below "
                f"upper = {self.upper!r}"
            )


_SHELL_FIELDS = {f.name for f in fields(ShellParameters)} - {"n_zones_per_half",
                                                             "lower_loss_profile"}
_PROFILE_FIELDS = {f.name for f in fields(HotShutdownProfile)}

_ELEMENT_M = ShellParameters().element_length_m  # of the default shell [m]

#: The default free parameters of :func:`calibrate` and their plausible bounds:
#: the lower half's thermal mass per element (nozzle chests, inlet and outlet
#: sections: 1.0-1.9 x the upper half's 3.2 t) and the insulation loss of an
#: upper zone (0.6-3.5 W/(m^2 K) over the 1.7 m^2 of a zone, thermal bridges
#: included), which set the two fitted targets.
DEFAULT_FREE = (
    FreeParameter("mass_per_length_lower_kg_per_m", 3200.0 / _ELEMENT_M, 6000.0 / _ELEMENT_M),
    FreeParameter("blanket_loss_upper_W_per_K", 1.0, 6.0),
)


def with_values(params: ShellParameters, profile: HotShutdownProfile,
                names: Sequence[str], values: Sequence[float]):
    """Copies of ``params`` and ``profile`` with the named fields set to ``values``."""
    shell = {n: float(v) for n, v in zip(names, values, strict=True) if n in _SHELL_FIELDS}
    prof = {n: float(v) for n, v in zip(names, values, strict=True) if n in _PROFILE_FIELDS}
    return replace(params, **shell), replace(profile, **prof)


def value_of(params: ShellParameters, profile: HotShutdownProfile, name: str) -> float:
    """Current value of a free parameter."""
    return float(getattr(params if name in _SHELL_FIELDS else profile, name))


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes
    ----------
    params, profile : ShellParameters, HotShutdownProfile
        The calibrated plant.
    free : tuple of FreeParameter
    start, values : tuple of float
        Free-parameter values at the start and at the end.
    metrics : CooldownMetrics
        The calibrated plant's uncontrolled cooldown.
    residuals : ndarray
        :meth:`CooldownTargets.residuals` at the end (% points, hours).
    met : dict of str to bool
        :meth:`CooldownTargets.check` at the end.
    evaluations : int
        Cooldowns simulated by the optimiser.
    success : bool
        The optimiser converged and every target is met.
    message : str
    """

    params: ShellParameters
    profile: HotShutdownProfile
    free: tuple
    start: tuple
    values: tuple
    metrics: CooldownMetrics
    residuals: np.ndarray = field(repr=False)
    met: dict
    evaluations: int
    success: bool
    message: str


def calibrate(
    params: ShellParameters,
    profile: HotShutdownProfile,
    targets: CooldownTargets | None = None,
    free: Sequence[FreeParameter] = DEFAULT_FREE,
    duration_s: float = COOLDOWN_S,
    dt_s: float = 60.0,
) -> CalibrationResult:
    """Fit the free parameters, within their bounds, to the cooldown targets.

    ``scipy.optimize.least_squares`` (trust-region reflective) on the
    residuals of :meth:`CooldownTargets.residuals`, one uncontrolled cooldown
    per evaluation; the free parameters are scaled by their bounds. With as
    many free parameters as fitted targets (two) the fit is exact where the
    targets are reachable. The start (``params``, ``profile``) must already
    show a U then a reverse-U: without a sag the peak-to-peak has no gradient.
    """
    from scipy.optimize import least_squares

    targets = targets or CooldownTargets()
    free = tuple(free)
    names = [f.name for f in free]
    if len(set(names)) != len(names):
        raise ValueError(f"free parameters repeat a name: {names}")
    lo = np.array([f.lower for f in free])
    hi = np.array([f.upper for f in free])
    start = np.array([value_of(params, profile, n) for n in names])
    for f, v in zip(free, start, strict=True):
        if not f.lower <= v <= f.upper:
            raise ValueError(
                f"start value of {f.name} = {v!r} is outside its bounds [{f.lower:g}, {f.upper:g}]"
            )

    def residuals(v):
        p, prof = with_values(params, profile, names, v)
        return targets.residuals(uncontrolled_metrics(p, prof, None, duration_s, dt_s))

    fit = least_squares(residuals, start, bounds=(lo, hi), x_scale=hi - lo,
                        diff_step=1e-4, xtol=1e-10, ftol=1e-10)
    p, prof = with_values(params, profile, names, fit.x)
    m = uncontrolled_metrics(p, prof, None, duration_s, dt_s)
    met = targets.check(m)
    return CalibrationResult(
        params=p, profile=prof, free=free, start=tuple(start.tolist()),
        values=tuple(fit.x.tolist()), metrics=m, residuals=targets.residuals(m), met=met,
        evaluations=int(fit.nfev), success=bool(fit.success and all(met.values())),
        message=str(fit.message),
    )


@dataclass(frozen=True)
class HoldCapacity:
    """Whether the heaters hold the lower zones against a lower-shell loss factor.

    Attributes
    ----------
    loss_lower_factor : float
        Multiplier of all lower-half losses [-].
    held : bool
        No lower zone ends more than the relay band below its reference, and no
        lower heater is on for the whole hold window.
    duty_lower : ndarray, shape (n,)
        Fraction of the hold window each lower zone's heater was on [-].
    shortfall_K : ndarray, shape (n,)
        Mean of (reference - zone temperature) over the hold window, per lower
        zone; about 0 when held [K].
    """

    loss_lower_factor: float
    held: bool
    duty_lower: np.ndarray
    shortfall_K: np.ndarray


def hold_capacity(
    params: ShellParameters,
    profile: HotShutdownProfile,
    loss_lower_factor: float,
    controller: ControllerParameters | None = None,
    duration_s: float = COOLDOWN_S,
    window_s: float = 100 * 3600.0,
    dt_s: float = 60.0,
) -> HoldCapacity:
    """Closed loop with the paper's controller and the lower-shell losses x factor.

    The hold window is the last ``window_s`` of the run. ``controller``
    defaults to the paper's cascade (K = 50 I K/mm, hold 300 degC) on this
    plant's natural profile.
    """
    from turbineshell.core.controller import default_natural_profile

    controller = controller or ControllerParameters(
        mode=MODE_FULL, natural_profile_K=default_natural_profile(params, profile))
    cond = PlantConditions(n_zones=params.n_zones, loss_lower_factor=loss_lower_factor)
    _, traj = simulate(params, profile, controller, cond, duration_s=duration_s, dt_s=dt_s,
                       record_every=1, track_hold=False)
    n = params.n_zones_per_half
    window = traj.time_s >= traj.time_s[-1] - window_s
    lower_nodes = StateLayout(n).zone_nodes[n:]  # shell states come first: same indices
    zone_T = traj.shell_K[window][:, lower_nodes, 0]
    refs = traj.references_K[window][:, n:, 0]
    duty = traj.heater_on[window][:, n:, 0].mean(axis=0)
    shortfall = (refs - zone_T).mean(axis=0)
    final_gap = refs[-1] - zone_T[-1]
    held = bool(np.all(duty < 1.0) and np.all(final_gap <= controller.hysteresis_K))
    return HoldCapacity(loss_lower_factor, held, duty, shortfall)


@dataclass(frozen=True)
class HeaterSizing:
    """The heater power window in which losses x ``held`` are held and x ``not_held`` are not.

    Attributes
    ----------
    held_factor, not_held_factor : float
        Lower-shell loss factors (the paper: 6 and 7) [-].
    min_power_held_W : float
        Smallest power that holds ``held_factor`` (to ``resolution_W``) [W].
    min_power_not_held_W : float
        Smallest power that would hold ``not_held_factor`` [W].
    power_W : float
        The chosen power: the middle of the window, rounded to ``resolution_W`` [W].
    """

    held_factor: float
    not_held_factor: float
    min_power_held_W: float
    min_power_not_held_W: float
    power_W: float


def min_power_to_hold(params, profile, loss_lower_factor, lower_W, upper_W,
                      resolution_W=250.0, **kwargs) -> float:
    """Smallest heater power [W] within ``[lower_W, upper_W]`` that holds the factor
    (bisection on :func:`hold_capacity`, to ``resolution_W``)."""
    def holds(power):
        return hold_capacity(replace(params, heater_power_W=power), profile,
                             loss_lower_factor, **kwargs).held

    if not holds(upper_W):
        raise ValueError(
            f"heater_power_W = {upper_W!r} does not hold loss_lower_factor = "
            f"{loss_lower_factor!r}: raise the upper bound"
        )
    if holds(lower_W):
        return float(lower_W)
    lo, hi = float(lower_W), float(upper_W)
    while hi - lo > resolution_W:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if holds(mid) else (mid, hi)
    return hi


def size_heater(params: ShellParameters, profile: HotShutdownProfile, held: float = 6.0,
                not_held: float = 7.0, lower_W: float = 1e3, upper_W: float = 1e5,
                resolution_W: float = 250.0) -> HeaterSizing:
    """Heater power for the paper's cliff: losses x ``held`` held, x ``not_held`` not.

    Raises ``ValueError`` if the window is empty (more power holds ``held`` than
    ``not_held``, which a monotone plant cannot show).
    """
    p_held = min_power_to_hold(params, profile, held, lower_W, upper_W, resolution_W)
    p_not = min_power_to_hold(params, profile, not_held, p_held, upper_W, resolution_W)
    if p_not <= p_held:
        raise ValueError(
            f"no heater power holds x{held:g} but not x{not_held:g}: "
            f"{p_held:.0f} W holds both"
        )
    # each bisection returns the top of a bracket (hi - resolution, hi]: the window's
    # middle is half a resolution below the middle of the two returned powers
    power = resolution_W * round(0.5 * (p_held + p_not - resolution_W) / resolution_W)
    return HeaterSizing(held, not_held, p_held, p_not, float(power))


__all__ = [
    "COOLDOWN_END_K",
    "DEFAULT_FREE",
    "CalibrationResult",
    "CooldownMetrics",
    "CooldownTargets",
    "FreeParameter",
    "HeaterSizing",
    "HoldCapacity",
    "calibrate",
    "hold_capacity",
    "min_power_to_hold",
    "size_heater",
    "metrics_of",
    "uncontrolled_cooldown",
    "uncontrolled_metrics",
    "value_of",
    "with_values",
]
