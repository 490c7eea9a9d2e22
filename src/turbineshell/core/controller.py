r"""Cascaded shell-deflection controller (the paper's Section IV).

Inner loop
    One relay per zone, executed every ``sample_period_s``: the heater is
    switched on when the zone thermocouple reads below ``ref - band/2``, off
    above ``ref + band/2``, and keeps its state inside the band.

References
    The *hold profile* follows the natural axial profile of the shell scaled
    towards ambient so that its coldest station sits at the desired minimum
    hold temperature::

        hold_j = T_amb + (T_hold - T_amb) (nat_j - T_amb) / (min_j nat_j - T_amb)

    During the cooldown the shell is hotter than the hold profile, so the base
    reference of station ``j`` follows the natural cooldown of its cooler zone:
    ``base_j = max(hold_j, m_j)`` with ``m_j`` the lowest reading of
    ``min(T_u,j, T_l,j)`` so far. Without deflection feedback no heater runs
    while the shell cools naturally towards the hold profile, and the
    outer-loop correction (below) decides which half of a station is heated.
    The running minimum matters: a base that rose with a heated zone (the
    station mean, or the current cooler zone) would ratchet the whole shell
    upward whenever the outer loop asks for heat, e.g. against a stuck heater.

Outer loop
    The deflection estimate at the zone stations (from the deflection model
    fed with the measured zone temperatures) is compared with the desired
    profile, ``e = y_des - y_est`` [m], and multiplied by the square gain matrix
    ``K`` [K/m], giving the correction ``c = K e`` [K].
    It is summed into the references of the two zones of each station, with
    the sign of the half::

        ref_upper,j = base_j + c_j,     ref_lower,j = base_j - c_j

    The demanded top-to-bottom differential of station ``j`` is thus ``2 c_j``.
    Sign: a hogging shell (``y > 0``, upper hotter) gives ``e < 0``, so the upper
    references drop and the lower references rise. With failed lower heaters
    the lower zones cannot follow, and the outer loop lowers the references of
    the upper zones above them (the paper's Figure 6). Deflection station ``j``
    (``x_j = j h``) maps onto zones ``j`` (upper) and ``n + j`` (lower).

Integral action (the ``robust`` design; zero in the paper's)
    ``c = K e + i`` with ``i`` integrating ``K_i e`` [K/s] once per sample. The
    integral moves only in a direction in which the station still has authority
    (its upper zone can heat more or its lower zone less, or the reverse): a
    saturated reference, a heat-only relay that is already off, or a zone out of
    the allocation stops it (conditional-integration anti-windup,
    :func:`turbineshell.core.rules.integral_update`).

Fault accommodation from the heater power feedback (``accommodation``)
    Every sample compares the commands of the last two samples with whether the
    heater drew power over the last step: commanded on (both) and no power, the
    heater is *failed*; commanded off (both) and power, its relay is *stuck
    closed* (two samples: a master that delivers commands one step late must
    not make a relay that has just switched look faulty). The flag latches with
    its detection time. A flagged zone leaves the allocation: it is commanded
    off and the other zone of its station carries the whole differential ``2 c``
    (:func:`turbineshell.core.rules.reference_pair`); the integrals of the
    neighbouring stations take up what the station cannot. With ``isolation``
    the controller also opens the zone's isolation contactor (a plant input)
    when it flags a stuck-closed relay, so that the zone becomes a failed heater.

Modes
    ``MODE_OFF`` (heaters never on: the uncontrolled baseline),
    ``MODE_INNER`` (relays on the base references plus a fixed differential
    offset, ``ref_upper = base + offset/2``, ``ref_lower = base - offset/2``;
    no deflection feedback), ``MODE_FULL`` (both loops).

Limits
    References are clipped to ``[reference_min_K, reference_max_K]``; the
    default maximum keeps a blanket whose heater stays on below its maximum
    temperature (blanket rise over the shell ~ P / (A_s h_c) = 55 K).

Arrays carry a trailing runs axis, e.g. zone temperatures ``(2 n, n_runs)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import rules
from .deflection import DeflectionModel
from .observer import ThermocoupleCheck, observer_design
from .parameters import HotShutdownProfile, ShellParameters
from .validation import check_fields, check_int_range, check_range, check_vector

MODE_OFF, MODE_INNER, MODE_FULL = 0, 1, 2
#: ``blanket_limit_K`` that means "no over-temperature cutout" [K].
BLANKET_LIMIT_OFF_K = 1.0e4
MODE_NAMES = {"off": MODE_OFF, "inner": MODE_INNER, "full": MODE_FULL}


def default_natural_profile(
    params: ShellParameters | None = None, profile: HotShutdownProfile | None = None
) -> tuple[float, ...]:
    """Natural axial profile at the zone stations: the hot-shutdown shape [K]."""
    params = params or ShellParameters()
    profile = profile or HotShutdownProfile()
    xi = params.node_positions_m[1:-1] / params.span_m
    return tuple(float(v) for v in profile.upper(xi))


@dataclass(frozen=True)
class ControllerParameters:
    """Tunable parameters of the cascaded controller.

    Parameters
    ----------
    n_zones_per_half : int
        Stations per half [-]; K is ``n x n``.
    mode : int
        ``MODE_OFF`` = 0, ``MODE_INNER`` = 1, ``MODE_FULL`` = 2.
    sample_period_s : float
        Relay execution period [s]. 60 s: a heated element warms by about
        1.2 K per minute with its heater on (d11: 34 kW into an upper
        element's 1.76 MJ/K), inside the 2 K band, so the limit cycle is set
        mostly by the band; the blanket's own time constant is about 90 s.
    hysteresis_K : float
        Full width of the relay band [K].
    hold_min_K : float
        Desired minimum hold temperature [K] (300 degC).
    ambient_K : float
        Ambient temperature used by the hold-profile scaling [K].
    natural_profile_K : tuple of float
        Natural axial profile at the ``n`` stations [K].
    gain_K_per_m : tuple of float
        Row-major ``n x n`` outer-loop gain K [K/m]; the paper's 50 K/mm is
        ``5e4`` K/m on the diagonal.
    desired_deflection_m : tuple of float
        Desired deflection at the ``n`` stations [m] (default zero).
    inner_offset_K : float
        Fixed differential offset of the inner-loop-only mode [K].
    reference_min_K, reference_max_K : float
        Reference limits [K].
    integral_gain_K_per_m_s : tuple of float
        Row-major ``n x n`` integral gain K_i [K/(m s)] (zero: no integral, the paper).
    integral_limit_K : float
        Bound of each station's integral [K].
    accommodation : bool
        Detect heater faults from the power feedback, latch them and re-allocate.
    isolation : bool
        With ``accommodation``: open the isolation contactor of a zone whose relay
        is stuck closed (acts only where the plant has the contactors).
    feedback_fraction : float
        A heater "draws power" above this fraction of its rated power [-].
    blanket_limit_K : float
        Blanket over-temperature cutout: a heater is held off while its blanket
        thermocouple reads at or above this [K]; the default 1e4 K never acts (the
        paper has no cutout).
    sensor_check : bool
        Check the zone thermocouples against the observer (:mod:`turbineshell.core.observer`),
        latch the faulty ones and use the observer's estimate in their place (false: the
        paper, which trusts every reading).
    observer_process_noise_K : float
        Observer design: process noise per sample on every temperature state [K].
    observer_sensor_noise_K : float
        Observer design: noise of each thermocouple [K].
    observer_disturbance_K : float
        Observer design: process noise of one disturbance state per zone [K per sample]
        (0: no disturbance states).
    residual_threshold_K : tuple of float
        Level threshold of each zone thermocouple's residual [K] (``2 n`` values; the
        default 1000 K never acts).
    residual_persistence : int
        Consecutive samples over the level threshold that flag a thermocouple [-].
    jump_threshold_K : tuple of float
        Jump threshold of each zone thermocouple [K] (``2 n`` values): a residual that
        changes by more between two samples is flagged (the default 1000 K never acts).
    reading_min_K, reading_max_K : float
        Plausible range of a zone reading [K]; outside (an open circuit reads up-scale,
        1473 K) the thermocouple is flagged at once. The top, 1400 K, is above what a
        shell reaches short of relays welded closed with no contactor to open (then the
        paper's controller takes an element to the FMUs' 1500 K input limit,
        docs/table1.md).
    flatline_K : float
        A zone reading that moves by no more than this between samples [K] ...
    flatline_samples : int
        ... for this many samples running is frozen, and flagged [-].
    """

    n_zones_per_half: int = 10
    mode: int = MODE_FULL
    sample_period_s: float = 60.0
    hysteresis_K: float = 2.0
    hold_min_K: float = 300.0 + 273.15
    ambient_K: float = 298.15
    natural_profile_K: tuple[float, ...] = None
    gain_K_per_m: tuple[float, ...] = None
    desired_deflection_m: tuple[float, ...] = None
    inner_offset_K: float = 0.0
    reference_min_K: float = 273.15
    reference_max_K: float = 600.0 + 273.15 - 55.0
    integral_gain_K_per_m_s: tuple[float, ...] = None
    integral_limit_K: float = 300.0
    accommodation: bool = False
    isolation: bool = False
    feedback_fraction: float = 0.5
    blanket_limit_K: float = BLANKET_LIMIT_OFF_K
    sensor_check: bool = False
    observer_process_noise_K: float = 0.01
    observer_sensor_noise_K: float = 0.5
    observer_disturbance_K: float = 0.0
    residual_threshold_K: tuple[float, ...] = None
    residual_persistence: int = 3
    jump_threshold_K: tuple[float, ...] = None
    reading_min_K: float = 250.0
    reading_max_K: float = 1400.0
    flatline_K: float = 0.0
    flatline_samples: int = 10

    DEFAULT_GAIN_K_PER_M = 50.0e3
    #: Allowed closed range of every scalar field (also the FMU parameter ranges);
    #: hold_min_K must also exceed ambient_K and reference_max_K reference_min_K.
    RANGES = {
        "sample_period_s": (1e-3, 1e5),
        "hysteresis_K": (0.0, 100.0),
        "hold_min_K": (201.0, 1200.0),
        "ambient_K": (200.0, 400.0),
        "inner_offset_K": (-500.0, 500.0),
        "reference_min_K": (0.0, 2000.0),
        "reference_max_K": (0.0, 2000.0),
        "integral_limit_K": (0.0, 2000.0),
        "feedback_fraction": (0.01, 0.99),
        "blanket_limit_K": (300.0, BLANKET_LIMIT_OFF_K),
        "observer_process_noise_K": (1e-4, 100.0),
        "observer_sensor_noise_K": (1e-3, 100.0),
        "observer_disturbance_K": (0.0, 100.0),
        "reading_min_K": (0.0, 2000.0),
        "reading_max_K": (0.0, 2000.0),
        "flatline_K": (0.0, 100.0),
    }
    #: Allowed range of each residual threshold [K]; the largest never acts.
    THRESHOLD_RANGE_K = (0.0, 1000.0)
    THRESHOLD_OFF_K = THRESHOLD_RANGE_K[1]

    def __post_init__(self):
        n = check_int_range("n_zones_per_half", self.n_zones_per_half, 1, 1000)
        check_int_range("mode", self.mode, MODE_OFF, MODE_FULL)
        check_fields(self, self.RANGES)
        check_range("hold_min_K", self.hold_min_K, self.ambient_K + 1.0, 1200.0)
        if self.natural_profile_K is None:
            object.__setattr__(self, "natural_profile_K", default_natural_profile())
        nat = check_vector("natural_profile_K", self.natural_profile_K, n, 200.0, 1500.0)
        object.__setattr__(self, "natural_profile_K", nat)
        if min(nat) <= self.ambient_K:
            raise ValueError(
                f"natural_profile_K minimum = {min(nat)!r} must exceed ambient_K = "
                f"{self.ambient_K!r}"
            )
        if self.gain_K_per_m is None:
            gain = self.DEFAULT_GAIN_K_PER_M * np.eye(n)
            object.__setattr__(self, "gain_K_per_m", tuple(gain.ravel().tolist()))
        object.__setattr__(
            self,
            "gain_K_per_m",
            check_vector("gain_K_per_m", self.gain_K_per_m, n * n, -1e9, 1e9),
        )
        if self.desired_deflection_m is None:
            object.__setattr__(self, "desired_deflection_m", (0.0,) * n)
        object.__setattr__(
            self,
            "desired_deflection_m",
            check_vector("desired_deflection_m", self.desired_deflection_m, n, -0.1, 0.1),
        )
        check_range("reference_max_K", self.reference_max_K, self.reference_min_K, 2000.0)
        if self.integral_gain_K_per_m_s is None:
            object.__setattr__(self, "integral_gain_K_per_m_s", (0.0,) * (n * n))
        object.__setattr__(
            self,
            "integral_gain_K_per_m_s",
            check_vector("integral_gain_K_per_m_s", self.integral_gain_K_per_m_s, n * n,
                         -1e9, 1e9),
        )
        for name in ("residual_threshold_K", "jump_threshold_K"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, (self.THRESHOLD_OFF_K,) * (2 * n))
            object.__setattr__(self, name, check_vector(name, getattr(self, name), 2 * n,
                                                        *self.THRESHOLD_RANGE_K))
        check_int_range("residual_persistence", self.residual_persistence, 1, 10_000)
        check_int_range("flatline_samples", self.flatline_samples, 1, 10_000_000)
        check_range("reading_max_K", self.reading_max_K, self.reading_min_K, 2000.0)
        for name in ("accommodation", "isolation", "sensor_check"):
            value = getattr(self, name)
            if value not in (0, 1, True, False):
                raise ValueError(f"{name} = {value!r} must be a bool (0 or 1)")
            object.__setattr__(self, name, bool(value))
        if self.isolation and not self.accommodation:
            raise ValueError("isolation = True needs accommodation = True (the contactor "
                             "opens on a detected stuck-closed relay)")

    @cached_property
    def gain_matrix(self) -> np.ndarray:
        """Outer-loop gain K as an ``n x n`` array [K/m]."""
        n = self.n_zones_per_half
        return np.asarray(self.gain_K_per_m).reshape(n, n)

    @cached_property
    def integral_matrix(self) -> np.ndarray:
        """Integral gain K_i as an ``n x n`` array [K/(m s)]."""
        n = self.n_zones_per_half
        return np.asarray(self.integral_gain_K_per_m_s).reshape(n, n)

    @cached_property
    def has_integral(self) -> bool:
        """Whether the outer loop integrates (any K_i entry non-zero)."""
        return bool(np.any(self.integral_matrix != 0.0))

    @cached_property
    def hold_profile_K(self) -> np.ndarray:
        """Hold reference of each station [K] (see the module docstring)."""
        nat = np.asarray(self.natural_profile_K)
        amb = self.ambient_K
        return amb + (self.hold_min_K - amb) * (nat - amb) / (nat.min() - amb)

    @cached_property
    def hold_column(self) -> np.ndarray:
        """:attr:`hold_profile_K` as a column ``(n, 1)`` [K]."""
        return self.hold_profile_K[:, None]

    @cached_property
    def desired_deflection(self) -> np.ndarray:
        """Desired deflection as a column ``(n, 1)`` [m]."""
        return np.asarray(self.desired_deflection_m)[:, None]


def outer_loop_correction(cp: ControllerParameters, y_est_m: np.ndarray) -> np.ndarray:
    """Outer-loop correction ``c = K (y_des - y_est)`` [K], shape ``(n, n_runs)``."""
    return cp.gain_matrix @ (cp.desired_deflection - y_est_m)


def zone_references(
    cp: ControllerParameters, cooled_to_K: np.ndarray, y_est_m: np.ndarray | None = None,
    out: np.ndarray | None = None, *, correction_K: np.ndarray | None = None,
) -> np.ndarray:
    """Zone temperature references [K], shape ``(2 n, n_runs)``.

    Parameters
    ----------
    cp : ControllerParameters
    cooled_to_K : ndarray, shape (n, n_runs)
        Lowest temperature the cooler zone of each station has read so far [K]
        (see :class:`CascadedController`).
    y_est_m : ndarray, shape (n, n_runs), optional
        Estimated deflection at the zone stations [m]; ``MODE_FULL`` needs it
        unless ``correction_K`` is given.
    out : ndarray, shape (2 n, n_runs), optional
        Buffer for the result (saves allocations in large batches).
    correction_K : ndarray, shape (n, n_runs), optional
        The outer-loop correction :func:`outer_loop_correction` already
        computed by the caller [K] (a batch folds K into its estimate map).
    """
    base = np.maximum(cp.hold_column, cooled_to_K)
    return _references_from_base(cp, base, _correction(cp, y_est_m, correction_K), out)


def _correction(cp: ControllerParameters, y_est_m, correction_K):
    """What the references add to (upper) and subtract from (lower) the base [K]."""
    if cp.mode != MODE_FULL:
        return 0.5 * cp.inner_offset_K
    if correction_K is not None:
        return correction_K
    if y_est_m is not None:
        return outer_loop_correction(cp, y_est_m)
    raise ValueError("MODE_FULL needs the deflection estimate y_est_m or correction_K")


def _references_from_base(cp, base, correction, out=None):
    """``clip(base +- correction)`` (upper zones +, lower zones -) [K]."""
    n = cp.n_zones_per_half
    refs = np.empty((2 * n, base.shape[1])) if out is None else out
    refs[:n], refs[n:] = rules.reference_pair(base, correction, False, False,
                                              cp.reference_min_K, cp.reference_max_K)
    return refs


def relay_update(
    heater_on: np.ndarray, t_zone: np.ndarray, refs: np.ndarray, hysteresis_K: float,
) -> np.ndarray:
    """One relay execution per zone: new on/off commands (bool array).

    On below ``ref - band/2``, off above ``ref + band/2``, unchanged between
    (:func:`turbineshell.core.rules.relay`).

    Parameters
    ----------
    heater_on : ndarray of bool
        Commands held until now.
    t_zone, refs : ndarray
        Zone temperatures and references [K], the shape of ``heater_on``.
    hysteresis_K : float
        Full band width [K].
    """
    return rules.relay(heater_on, t_zone, refs, 0.5 * hysteresis_K)


#: Latched heater fault of a zone (:attr:`CascadedController.fault_kind`).
FAULT_NONE, FAULT_FAILED, FAULT_STUCK = 0, 1, 2


class CascadedController:
    """Sampled cascaded controller for one or many runs.

    The controller executes at integer multiples of ``sample_period_s``; call
    :meth:`execute` with the measurements at such an instant and hold the
    returned commands until the next one.

    Parameters
    ----------
    cp : ControllerParameters
    n_runs : int

    Attributes
    ----------
    heater_on : ndarray of bool, shape (2 n, n_runs)
        The relay commands of the last sample.
    references : ndarray, shape (2 n, n_runs)
        Zone references of the last sample [K].
    integral_K : ndarray, shape (n, n_runs)
        Integral of the outer loop per station [K].
    fault_kind : ndarray of int, shape (2 n, n_runs)
        Latched fault per zone: ``FAULT_NONE``, ``FAULT_FAILED``, ``FAULT_STUCK``.
    detection_time_s : ndarray, shape (2 n, n_runs)
        Time of the sample that latched the fault [s] (NaN: none).
    isolate : ndarray of bool, shape (2 n, n_runs)
        Isolation contactor commanded open.
    """

    #: The attributes that change from sample to sample (what an FMU state must hold;
    #: everything else follows from ``cp``).
    STATE_FIELDS = ("heater_on", "heater_on_before", "references", "cooled_to", "base",
                    "integral_K", "fault_kind", "detection_time_s", "isolate",
                    "readings_used_K")

    def __init__(self, cp: ControllerParameters, n_runs: int = 1):
        self.cp = cp
        self.n_runs = n_runs
        n = cp.n_zones_per_half
        self.heater_on = np.zeros((2 * n, n_runs), dtype=bool)
        #: the commands of the sample before the last
        self.heater_on_before = np.zeros((2 * n, n_runs), dtype=bool)
        self.references = np.zeros((2 * n, n_runs))
        #: lowest reading of each station's cooler zone so far [K]
        self.cooled_to = np.full((n, n_runs), np.inf)
        #: base reference of each station, max(hold profile, cooled_to) [K]
        self.base = np.empty((n, n_runs))
        self.integral_K = np.zeros((n, n_runs))
        self.fault_kind = np.zeros((2 * n, n_runs), dtype=np.int8)
        self.detection_time_s = np.full((2 * n, n_runs), np.nan)
        self.isolate = np.zeros((2 * n, n_runs), dtype=bool)
        #: the thermocouple check (``sensor_check``), else None
        self.check = thermocouple_check(cp, n_runs) if cp.sensor_check else None
        #: the readings the relays and the outer loop used at the last sample [K]
        self.readings_used_K = np.zeros((2 * n, n_runs))

    def retune(self, cp: ControllerParameters) -> None:
        """Take new tunable parameters during a run, keeping every state (the relays,
        the integrals, the latched faults, the observer); the thermocouple check takes
        the new thresholds and persistence. The sample period and the observer's design
        must not change (the FMU refuses that)."""
        self.cp = cp
        if self.check is not None:
            self.check.retune(cp.residual_threshold_K, cp.residual_persistence,
                              cp.reading_min_K, cp.reading_max_K, cp.flatline_K,
                              cp.flatline_samples, cp.jump_threshold_K)

    @property
    def out_of_allocation(self) -> np.ndarray:
        """Zones with a latched heater fault or thermocouple fault (bool,
        ``(2 n, n_runs)``): a zone whose temperature is only estimated is not heated
        blind (its heater off, the station's other zone carries the differential)."""
        return (self.fault_kind != FAULT_NONE) | self.sensor_flagged

    def execute(self, t_zone: np.ndarray, y_est_m: np.ndarray | None = None, *,
                correction_K: np.ndarray | None = None,
                integral_rate_K_per_s: np.ndarray | None = None,
                drawing: np.ndarray | None = None, t_blanket_K: np.ndarray | None = None,
                time_s: float = np.nan) -> np.ndarray:
        """Run one controller sample; return the heater commands (bool).

        Parameters
        ----------
        t_zone : ndarray, shape (2 n, n_runs)
            Zone temperatures [K].
        y_est_m : ndarray, shape (n, n_runs), optional
            Deflection estimate at the zone stations [m] (``MODE_FULL``).
        correction_K, integral_rate_K_per_s : ndarray, shape (n, n_runs), optional
            Instead of ``y_est_m``: ``K (y_des - y_est)`` [K] and
            ``K_i (y_des - y_est)`` [K/s] (a batch folds both into its output map).
        drawing : ndarray of bool, shape (2 n, n_runs), optional
            Whether each heater drew power over the last step (the power feedback);
            needed for ``accommodation``.
        t_blanket_K : ndarray, shape (2 n, n_runs), optional
            Blanket thermocouples [K], for the over-temperature cutout (needed
            when ``blanket_limit_K`` is finite).
        time_s : float
            Time of this sample [s], recorded as the detection time of a new fault.
        """
        cp, n = self.cp, self.cp.n_zones_per_half
        if self.check is not None:
            t_zone, y_est_m, correction_K, integral_rate_K_per_s = self._validated(
                t_zone, y_est_m, correction_K, integral_rate_K_per_s, drawing, time_s)
        self.readings_used_K = t_zone
        # running minimum of each station's cooler zone, floored at the hold profile
        # (kept apart: the hold profile is tunable, the running minimum must survive it)
        self.cooled_to = np.minimum(self.cooled_to, np.minimum(t_zone[:n], t_zone[n:]))
        self.base = np.maximum(self.cooled_to, cp.hold_column)
        if cp.mode == MODE_OFF:
            self.heater_on = np.zeros_like(self.heater_on)
            self.references[:] = cp.reference_min_K
            return self.heater_on
        if cp.accommodation and drawing is not None:
            self._latch_faults(drawing, time_s)
        out = self.out_of_allocation
        correction, rate = self._correction(y_est_m, correction_K, integral_rate_K_per_s)
        half = 0.5 * cp.hysteresis_K
        ref_u, ref_l = rules.reference_pair(self.base, correction, out[:n], out[n:],
                                            cp.reference_min_K, cp.reference_max_K)
        self.references = np.concatenate([ref_u, ref_l])
        self.heater_on_before = self.heater_on
        permitted = True
        if cp.blanket_limit_K < BLANKET_LIMIT_OFF_K:
            if t_blanket_K is None:
                raise ValueError("blanket_limit_K below 1e4 K needs the blanket temperatures")
            permitted = rules.blanket_permits(t_blanket_K, cp.blanket_limit_K)
        self.heater_on = rules.zone_command(
            rules.relay(self.heater_on, t_zone, self.references, half), permitted, out)
        if rate is not None:
            can_raise = rules.can_raise_differential(
                ref_u, t_zone[n:], ref_l, out[:n], out[n:], cp.reference_max_K, half)
            can_lower = rules.can_raise_differential(
                ref_l, t_zone[:n], ref_u, out[n:], out[:n], cp.reference_max_K, half)
            self.integral_K = rules.integral_update(
                self.integral_K, rate, cp.sample_period_s, can_raise, can_lower,
                cp.integral_limit_K)
        return self.heater_on

    def _validated(self, t_zone, y_est_m, correction_K, integral_rate_K_per_s, drawing,
                   time_s):
        """The thermocouple check: the readings with the flagged ones replaced by the
        observer's estimate, and the deflection estimate (or the corrections made from
        it) moved by what the replacement changes (the estimate is linear in them)."""
        drawing = self.heater_on if drawing is None else drawing
        validated = self.check.update(t_zone, drawing, time_s)
        if not self.check.suspect.any():
            return t_zone, y_est_m, correction_K, integral_rate_K_per_s
        moved = self._estimate_map @ (validated - t_zone)  # [m] at the zone stations
        if y_est_m is not None:
            y_est_m = y_est_m + moved
        if correction_K is not None:
            correction_K = correction_K - self.cp.gain_matrix @ moved
        if integral_rate_K_per_s is not None:
            integral_rate_K_per_s = integral_rate_K_per_s - self.cp.integral_matrix @ moved
        return validated, y_est_m, correction_K, integral_rate_K_per_s

    @cached_property
    def _estimate_map(self) -> np.ndarray:
        n = self.cp.n_zones_per_half
        return DeflectionModel(ShellParameters(n_zones_per_half=n)).zone_estimate_map(n)

    @property
    def sensor_flagged(self) -> np.ndarray:
        """Latched thermocouple faults (bool, ``(2 n, n_runs)``; all false without the
        check)."""
        if self.check is None:
            return np.zeros_like(self.heater_on)
        return self.check.flagged

    @property
    def sensor_detection_time_s(self) -> np.ndarray:
        """Time each thermocouple was flagged [s] (NaN: never), ``(2 n, n_runs)``."""
        if self.check is None:
            return np.full(self.heater_on.shape, np.nan)
        return self.check.detection_time_s

    def _correction(self, y_est_m, correction_K, integral_rate_K_per_s):
        """``(c, K_i e)``: what the references add to (upper) and subtract from (lower)
        the base [K] (:func:`_correction` plus the integral), and the integral's rate
        [K/s] (None without integral action)."""
        cp = self.cp
        correction = _correction(cp, y_est_m, correction_K)
        if cp.mode != MODE_FULL or not cp.has_integral:
            return correction, None
        if integral_rate_K_per_s is None and y_est_m is not None:
            integral_rate_K_per_s = cp.integral_matrix @ (cp.desired_deflection - y_est_m)
        return correction + self.integral_K, integral_rate_K_per_s

    def _latch_faults(self, drawing: np.ndarray, time_s: float) -> None:
        """Flag the zones whose power feedback contradicts the held command (latched)."""
        fresh = self.fault_kind == FAULT_NONE
        failed = rules.feedback_failed(self.heater_on, self.heater_on_before, drawing) & fresh
        stuck = rules.feedback_stuck(self.heater_on, self.heater_on_before, drawing) & fresh
        self.fault_kind[failed] = FAULT_FAILED
        self.fault_kind[stuck] = FAULT_STUCK
        self.detection_time_s[failed | stuck] = time_s
        if self.cp.isolation:
            self.isolate = self.fault_kind == FAULT_STUCK


def thermocouple_check(cp: ControllerParameters, n_runs: int = 1) -> ThermocoupleCheck:
    """The observer and residual test of ``cp`` (``sensor_check``), on the controller's
    model of the plant: the nominal ``d11`` plant and its hot shutdown."""
    params = ShellParameters(n_zones_per_half=cp.n_zones_per_half)
    design = observer_design(params, HotShutdownProfile(), cp.sample_period_s,
                             cp.observer_process_noise_K, cp.observer_sensor_noise_K,
                             cp.observer_disturbance_K)
    return ThermocoupleCheck(design, cp.residual_threshold_K, cp.residual_persistence,
                             cp.reading_min_K, cp.reading_max_K, n_runs, cp.flatline_K,
                             cp.flatline_samples, cp.jump_threshold_K, cp.sample_period_s)


def hold_reached(cp: ControllerParameters, t_zone: np.ndarray) -> np.ndarray:
    """True where some station's cooler zone is at or below its hold reference.

    ``t_zone`` has the zones on its first axis (``(2 n, ...)``); the result
    drops that axis. The first time this holds is the reported *time to hold*.
    """
    n = cp.n_zones_per_half
    cooler = np.minimum(t_zone[:n], t_zone[n:])
    limit = (cp.hold_profile_K + 0.5 * cp.hysteresis_K).reshape((n,) + (1,) * (cooler.ndim - 1))
    return (cooler <= limit).any(axis=0)


# --- named controllers -----------------------------------------------------------------

#: Blanket rating [K]: 1000 degC, the service limit taken for ceramic-bead (flexible
#: ceramic pad) heaters with Ni80Cr20 wire, below the wire's own 1200 degC limit in air.
BLANKET_RATING_K = 1000.0 + 273.15
#: Cutout setting of the robust design [K]: the rating less the ~113 K that one 60 s
#: sample of 34 kW can add to an 18 kJ/K blanket before the cutout can act (an air gap
#: stops its heat from leaving), rounded down to 850 degC.
ROBUST_BLANKET_LIMIT_K = 850.0 + 273.15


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
    """

    structure: str = "midspan-4"
    integral_rate_K_per_mm_h: float = 300.0
    hysteresis_K: float = 1.0
    proportional_K_per_mm: float = 50.0

    def __post_init__(self):
        if self.structure not in INTEGRAL_STRUCTURES:
            raise ValueError(f"structure = {self.structure!r} is unknown: valid structures "
                             f"are {', '.join(INTEGRAL_STRUCTURES)}")
        check_range("integral_rate_K_per_mm_h", self.integral_rate_K_per_mm_h, 0.0, 1e5)
        check_range("hysteresis_K", self.hysteresis_K, 0.0, 100.0)
        check_range("proportional_K_per_mm", self.proportional_K_per_mm, 0.0, 1e5)

    def parameters(self, params: ShellParameters | None = None, **overrides
                   ) -> ControllerParameters:
        """The controller for the plant ``params`` (its station sensitivity)."""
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
        )
        return ControllerParameters(**(fields | overrides))


#: Process noise of the robust controller's observer disturbances [K per sample]
#: (``python -m orchestration.analysis.sensors observer`` compares 0, 0.001 and 0.003
#: on the thermocouple rows of campaigns/sensors.toml; docs/sensors.md).
ROBUST_OBSERVER_DISTURBANCE_K = 0.001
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

    ``overrides`` replace fields (e.g. ``mode=MODE_INNER``).
    """
    if name == "paper":
        return ControllerParameters(**(_plant_fields(params or ShellParameters()) | overrides))
    if name == "robust":
        return ROBUST_DESIGN.parameters(params, **overrides)
    raise ValueError(f"controller {name!r} is unknown: valid controllers are "
                     f"{', '.join(CONTROLLER_NAMES)}")
