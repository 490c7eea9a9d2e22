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

from .parameters import HotShutdownProfile, ShellParameters
from .validation import check_fields, check_int_range, check_range, check_vector

MODE_OFF, MODE_INNER, MODE_FULL = 0, 1, 2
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
    }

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

    @cached_property
    def gain_matrix(self) -> np.ndarray:
        """Outer-loop gain K as an ``n x n`` array [K/m]."""
        n = self.n_zones_per_half
        return np.asarray(self.gain_K_per_m).reshape(n, n)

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
    """``clip(base +- correction)`` into ``out`` (upper zones +, lower zones -) [K]."""
    n = cp.n_zones_per_half
    refs = np.empty((2 * n, base.shape[1])) if out is None else out
    np.add(base, correction, out=refs[:n])
    np.subtract(base, correction, out=refs[n:])
    # the same as np.clip, without its Python wrapper (~10 us a call, per batch step)
    np.maximum(refs, cp.reference_min_K, out=refs)
    return np.minimum(refs, cp.reference_max_K, out=refs)


def relay_update(
    heater_on: np.ndarray, t_zone: np.ndarray, refs: np.ndarray, hysteresis_K: float,
    out: np.ndarray | None = None, work: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """One relay execution per zone: new on/off commands (bool array).

    On below ``ref - band/2``, off above ``ref + band/2``, unchanged between.

    Parameters
    ----------
    heater_on : ndarray of bool
        Commands held until now.
    t_zone, refs : ndarray
        Zone temperatures and references [K], the shape of ``heater_on``.
    hysteresis_K : float
        Full band width [K].
    out : ndarray of bool, optional
        Buffer for the result (must not be ``heater_on``).
    work : (ndarray of float, ndarray of bool), optional
        Scratch buffers of the same shape (large batches).
    """
    half = 0.5 * hysteresis_K
    if work is None:
        error = t_zone - refs
        keep = error <= half
    else:
        error, keep = work
        np.subtract(t_zone, refs, out=error)
        np.less_equal(error, half, out=keep)
    keep &= heater_on
    new = np.less(error, -half, out=out)
    return np.logical_or(new, keep, out=new)


class CascadedController:
    """Sampled cascaded controller for one or many runs.

    The controller executes at integer multiples of ``sample_period_s``; call
    :meth:`execute` with the measurements at such an instant and hold the
    returned commands until the next one. The returned array is one of two
    buffers the controller alternates between: it stays valid until the
    second-next call (copy it to keep it longer).

    Parameters
    ----------
    cp : ControllerParameters
    n_runs : int
    """

    def __init__(self, cp: ControllerParameters, n_runs: int = 1):
        self.cp = cp
        self.n_runs = n_runs
        n = cp.n_zones_per_half
        self.heater_on = np.zeros((2 * n, n_runs), dtype=bool)
        self._spare = np.zeros((2 * n, n_runs), dtype=bool)
        self.references = np.zeros((2 * n, n_runs))
        #: lowest reading of each station's cooler zone so far [K]
        self.cooled_to = np.full((n, n_runs), np.inf)
        #: base reference of each station, max(hold profile, cooled_to) [K]
        self.base = np.empty((n, n_runs))
        self._cooler = np.empty((n, n_runs))
        self._hold, self._hold_of = None, None
        self._work = (np.empty((2 * n, n_runs)), np.empty((2 * n, n_runs), dtype=bool))

    def execute(self, t_zone: np.ndarray, y_est_m: np.ndarray | None = None, *,
                correction_K: np.ndarray | None = None) -> np.ndarray:
        """Run one controller sample; return the heater commands (bool).

        Parameters
        ----------
        t_zone : ndarray, shape (2 n, n_runs)
            Zone temperatures [K].
        y_est_m : ndarray, shape (n, n_runs), optional
            Deflection estimate at the zone stations [m] (``MODE_FULL``).
        correction_K : ndarray, shape (n, n_runs), optional
            Instead of ``y_est_m``: the outer-loop correction ``K (y_des - y_est)`` [K].
        """
        cp, n = self.cp, self.cp.n_zones_per_half
        # running minimum of each station's cooler zone, floored at the hold profile
        # (kept apart: the hold profile is tunable, the running minimum must survive it)
        np.minimum(t_zone[:n], t_zone[n:], out=self._cooler)
        np.minimum(self.cooled_to, self._cooler, out=self.cooled_to)
        if self._hold_of is not cp:  # full-size: a broadcast maximum is twice as slow
            self._hold, self._hold_of = np.repeat(cp.hold_column, self.n_runs, axis=1), cp
        np.maximum(self.cooled_to, self._hold, out=self.base)
        if cp.mode == MODE_OFF:
            self.heater_on[:] = False
            self.references[:] = cp.reference_min_K
            return self.heater_on
        _references_from_base(cp, self.base, _correction(cp, y_est_m, correction_K),
                              out=self.references)
        new = relay_update(self.heater_on, t_zone, self.references, self.cp.hysteresis_K,
                           out=self._spare, work=self._work)
        self._spare, self.heater_on = self.heater_on, new
        return new


def heater_feedback_faults(
    command_held: np.ndarray, power_W: np.ndarray, heater_power_W: float
) -> np.ndarray:
    """Heaters whose power feedback disagrees with the command held over the last step.

    A heater commanded on that draws less than half its rated power has
    failed open (or its relay will not close); one commanded off that draws
    more has a relay stuck closed. Diagnostic only: the controller does not
    act on it (as in the paper).
    """
    return command_held != (power_W > 0.5 * heater_power_W)


def hold_reached(cp: ControllerParameters, t_zone: np.ndarray) -> np.ndarray:
    """True where some station's cooler zone is at or below its hold reference.

    ``t_zone`` has the zones on its first axis (``(2 n, ...)``); the result
    drops that axis. The first time this holds is the reported *time to hold*.
    """
    n = cp.n_zones_per_half
    cooler = np.minimum(t_zone[:n], t_zone[n:])
    limit = (cp.hold_profile_K + 0.5 * cp.hysteresis_K).reshape((n,) + (1,) * (cooler.ndim - 1))
    return (cooler <= limit).any(axis=0)
