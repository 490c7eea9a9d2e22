"""The cascaded controller's parameter record, :class:`ControllerParameters`, with its
validation and the matrices and profiles derived from it, and the controller's modes.

The law that runs on it is :mod:`turbineshell.core.controller.law`; the named designs
are in :mod:`turbineshell.core.controller.designs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from ..deflection import DeflectionModel
from ..parameters import HotShutdownProfile, ShellParameters, nominal_plant
from ..sample import (
    END_CELLS_MEASURED,
    END_CELLS_NEIGHBOURS,
    END_CELLS_OBSERVER,
    MODE_FULL,
    MODE_INNER,
    MODE_OFF,
)
from ..thermal import StateLayout, heat_capacities
from ..units import ZERO_CELSIUS_K, celsius_to_kelvin
from ..validation import check_fields, check_int_range, check_range, check_vector

#: ``blanket_limit_K`` that means "no over-temperature cutout" [K].
BLANKET_LIMIT_OFF_K = 1.0e4
#: The relaxed-blanket test (``ControllerParameters.blanket_check``): a blanket has
#: relaxed onto its element when it settled (moved by less than BLANKET_SETTLE_K [K]
#: against the zone's reading over one sample) at least BLANKET_RELAX_S and at most
#: BLANKET_RELAX_MAX_S after its heater stopped [s]: a healthy blanket (time constant
#: ``C_b / G_c``, 90 s) settles minutes after a pulse, one behind an air gap (30 min)
#: later.
BLANKET_RELAX_S = 300.0
BLANKET_RELAX_MAX_S = 900.0
BLANKET_SETTLE_K = 0.2
#: ... and through noisy transmitters, off at least this long [s]: 15 min. A blanket's
#: excess over its element decays by 0.615 per 60 s sample (measured: a 5-failed scenario
#: of campaigns/paper.toml), from up to 200 K after a four-sample pulse: 1.6 K after
#: 10 min (the first choice, which flagged healthy thermocouples there once the settle
#: was widened by the noise: 74 in 1000 such scenarios), 0.14 K after 15 min. 20 min
#: (0.01 K) flagged one, the flatline test's, but a drift of -5 K/h, whose heater the
#: controller keeps on, then went 158.8 h without an off period that long (745.7 %).
BLANKET_RELAX_NOISY_S = 900.0
#: ... and a blanket settles (``ControllerParameters.blanket_check``) on a move within
#: this many standard deviations of the noise of a move (``move_noise_K``; 3: a still
#: blanket's reading is missed at 0.3 % of samples), and stays settled within the noise's
#: bound (which it never exceeds). With the bound for both (1.79 K at sigma = q = 0.1 K),
#: a blanket behind an air gap, still moving 1.2-1.6 K a sample 15 min after its heater
#: stopped, counted as relaxed, and its learnt share flagged its healthy thermocouple
#: (campaigns/paper.toml through noise, "2 air gaps" zones 5 and 10, draw 1); with 3
#: sigma for both (0.82 K), a rest long enough to read was cut at the first noisy move,
#: and drifts went unread: 2 of 100 of +0.1 K/h, 3 of 100 of +1 K/h from 100 h missed.
SETTLE_SIGMAS = 3.0
#: The most a duplex thermocouple's two healthy elements differ on exact readings [K]:
#: two junctions of one sheath at one point read one temperature, and what their wires
#: and transmitters differ by is trimmed at commissioning; 0.5 K is an assumption (the
#: model's elements read the same temperature), not a measured tolerance.
PAIR_K = 0.5
#: The cutout's fail-safe (``ControllerParameters.blanket_failsafe``): a blanket whose
#: heater has just started must rise by at least this share of a healthy blanket's rise
#: over the sample, ``(P / G_c)(1 - exp(-T G_c / C_b))`` (83 K in 60 s; a contact
#: conductance half or twice nominal gives 96 K or 71 K) [-].
BLANKET_RISE_SHARE = 0.25
#: ``flatline_samples`` that never acts (the largest allowed).
FLATLINE_OFF_SAMPLES = 10_000_000
#: The plausible share a relaxed blanket loses to ambient, ``s = (T - T_b) / (T - T_amb)``
#: (``rules.relaxed_share``; physically ``G_amb / (G_c + G_amb)``, in ``(0, 1)``): learnt
#: 0.010 .. 0.095 over 120 variability draws, up to 0.39 with a half's losses x 7 (the
#: study's worst plant); the range is half the least and 1.5 times the most. A learnt share
#: outside (a blanket reading about as hot as its relaxed element or hotter, or losing
#: more) is its thermocouple's fault [-].
BLANKET_SHARE_RANGE = (0.005, 0.6)
#: After the relaxed-blanket test flags a zone, how long the mismatch may stay within its
#: threshold of its value at the flag before the blanket thermocouple is blamed (a bias
#: stays; a zone thermocouple's drift of 0.1 K/h grows by 1.6 K in that time; with 8 h
#: and half the threshold, 23 of the 100 scenarios of -0.1 K/h blamed the blanket) [s].
BLANKET_WATCH_S = 16 * 3600.0
#: The supervisor (``ControllerParameters.supervisor_zones``) counts relaxed-blanket flags
#: whose mismatch at the flag was at least this many times the threshold [-]: a step of
#: the blanket against its element. Measured with the supervisor off: a half's losses x 7
#: from 50 h flag at -38 to -58 K; three thermocouples drifting together at 0.1 to 5 K/h
#: at 1.31 to 3.8 K (the threshold 1.3 K).
SUPERVISOR_STEP = 5.0
MODE_NAMES = {"off": MODE_OFF, "inner": MODE_INNER, "full": MODE_FULL}


def default_natural_profile(
    params: ShellParameters | None = None, profile: HotShutdownProfile | None = None
) -> tuple[float, ...]:
    """Natural axial profile at the zone stations: the hot-shutdown shape [K].

    Parameters
    ----------
    params : ShellParameters, optional
        The plant (default ``d11``).
    profile : HotShutdownProfile, optional
        Its hot shutdown (default the nominal one).
    """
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
    blanket_check_K : float
        Relaxed blanket off its zone's reading by more flags the zone's thermocouple [K].
        At ``residual_persistence`` relaxed samples running (a drift; 1000 never acts;
        with ``sensor_check``; :func:`~turbineshell.core.sample.observer_test`).
    blanket_learn_s : float
        Until this time relaxed blankets teach each zone its loss share [s].
        The relaxed-blanket test compares from then on (``rules.relaxed_share``).
    blanket_proof_s : float
        Heater-on time since the blanket last read relaxed that starts a proof test [s].
        The controller then holds the heater off until the relaxed-blanket test has read
        its blanket (0: never; with ``sensor_check`` and noisy transmitters,
        ``transmitter_noise_K`` or ``transmitter_resolution_K`` set; paused while a
        thermocouple or heater is out; :func:`~turbineshell.core.rules.proof_due`). A
        heater the controller keeps busy leaves no rest long enough to read its blanket
        through noisy transmitters (15 min).
    supervisor_zones : int
        Zones flagged at once by the relaxed-blanket test on steps of
        :data:`SUPERVISOR_STEP` times its threshold or more, not blamed on their
        blankets, at which the supervisor takes the disagreement for no one sensor's
        fault: it releases those flags and has the shares learnt anew; the same again
        within the watch latches the safe mode, every heater off, until an explicit
        reset (0: no supervisor; with ``sensor_check``;
        :func:`~turbineshell.core.sample.observer_test`) [-].
    transmitter_noise_K, transmitter_resolution_K : float
        The thermocouples' noise standard deviation and quantisation step the check is
        set for [K] (0: exact readings): they widen the jump thresholds and the
        relaxed-blanket threshold by the most the noise can move a difference of two
        readings, and lengthen the flatline test (:attr:`check_jump_threshold_K`,
        :attr:`check_flatline_samples`; ``core.sensors.SensorNoise`` is the noise).
    prediction_gain : float
        How much of the heat each blanket holds above (or below) its element the
        outer loop's proportional part counts as already in the element [-]
        (:func:`~turbineshell.core.rules.committed_temperature`; 0: none, the paper).
        A lead: a relay pulse shows in the deflection estimate when it is sent, not
        minutes later when the blanket has passed it on.
    latency_compensation : bool
        Learn from the power feedback whether the commands reach the plant one step
        late (a Jacobi master, libcosim) and then count the pending pulse in the
        relays and the correction (false: the paper).
    end_cell_inference : bool
        Take the unheated end cells' temperatures in the deflection estimate from the
        observer, whose end cells follow their neighbouring zones' learned
        disturbances (:func:`~turbineshell.core.observer.end_cell_ties`), instead of
        equal to their neighbours; it acts only with ``sensor_check`` and disturbance
        states (``observer_disturbance_K > 0``): :attr:`infers_end_cells`.
    end_cell_thermocouples : bool
        The hardware option of a thermocouple on each of the four unheated end cells
        (upper node 0, upper node n + 1, lower node 0, lower node n + 1; node 0 at the
        turbine end x = 0): the deflection estimate takes the end cells' measured
        temperatures (noise-free and healthy, like the zone thermocouples) instead of
        the observer's estimates or their neighbours, with or without ``sensor_check``;
        it takes precedence over ``end_cell_inference`` (:attr:`end_cell_source`).
        False: the end cells are unmeasured (the paper's hardware).
    duplex_thermocouples : bool
        The hardware option of a duplex thermocouple in each zone: two elements in one
        sheath at the zone's point (inputs ``T_zone`` and ``T_zone2``), each with its
        own transmitter and faults. With ``sensor_check`` the zone reads their mean while
        they agree within :attr:`pair_K`; apart, the zone is flagged and the observer
        arbitrates (:func:`~turbineshell.core.sample.observer_test`); the element left
        reads alone. False: one element per zone (the paper's hardware).
    allocation_rate_per_s : float
        Integral rate of the outer loop that takes over a latched fault [1/s].
        Once a zone has a latched heater or thermocouple fault, the outer loop descends
        the weighted squared errors of the estimated deflection (the mid-span's weight
        1, each zone station's :attr:`allocation_station_weight`), shared among the
        stations that can still move their differential that way
        (:func:`~turbineshell.core.rules.allocation_share`, :attr:`allocation_map`); 0:
        the station-by-station loop whatever the faults (the paper).
    allocation_proportional : float
        Proportional gain of the outer loop that takes over a latched fault [-].
        Its correction is this gain times the descent step of the weighted errors on
        the committed temperatures; with the mid-span alone, it moves the estimated
        mid-span by this gain times its error.
    allocation_station_weight : float
        Weight of each zone station's deflection error under lost authority [-].
        Beside the mid-span's weight 1, in the loop that takes over a latched fault
        (:attr:`allocation_map`). 0: the mid-span alone, whatever the other stations
        do; larger: the loop holds the stations straighter and the mid-span less.
    allocation_prediction_gain : float
        Share of the blankets' heat the loop under lost authority counts as in the elements [-].
        :attr:`prediction_gain`'s counterpart in the loop that takes over a latched fault
        (:func:`~turbineshell.core.rules.committed_temperature`). Its own, because the
        two loops differ: the station loop's lead works against a proportional gain
        per station, this one's against the descent of the weighted errors.
    allocation_min_zones_out : int
        Zones out of the allocation at which the loop under lost authority takes over [-].
        Zones with a latched heater or thermocouple fault; below this count the
        station-by-station loop stays (one zone out: its station partner carries the
        whole differential).
    """

    n_zones_per_half: int = 10
    mode: int = MODE_FULL
    sample_period_s: float = 60.0
    hysteresis_K: float = 2.0
    hold_min_K: float = celsius_to_kelvin(300.0)
    ambient_K: float = 298.15
    natural_profile_K: tuple[float, ...] = None
    gain_K_per_m: tuple[float, ...] = None
    desired_deflection_m: tuple[float, ...] = None
    inner_offset_K: float = 0.0
    reference_min_K: float = ZERO_CELSIUS_K
    reference_max_K: float = celsius_to_kelvin(600.0) - 55.0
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
    blanket_check_K: float = 1000.0
    blanket_learn_s: float = 7200.0
    blanket_proof_s: float = 0.0
    supervisor_zones: int = 0
    transmitter_noise_K: float = 0.0
    transmitter_resolution_K: float = 0.0
    prediction_gain: float = 0.0
    latency_compensation: bool = False
    end_cell_inference: bool = False
    end_cell_thermocouples: bool = False
    duplex_thermocouples: bool = False
    allocation_rate_per_s: float = 0.0
    allocation_proportional: float = 0.0
    allocation_station_weight: float = 0.0
    allocation_prediction_gain: float = 0.0
    allocation_min_zones_out: int = 1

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
        "blanket_check_K": (0.0, 1000.0),
        "blanket_learn_s": (0.0, 1.0e7),
        "blanket_proof_s": (0.0, 1.0e7),
        "transmitter_noise_K": (0.0, 10.0),
        "transmitter_resolution_K": (0.0, 10.0),
        "prediction_gain": (0.0, 10.0),
        "allocation_rate_per_s": (0.0, 1.0),
        "allocation_proportional": (0.0, 100.0),
        "allocation_station_weight": (0.0, 1000.0),
        "allocation_prediction_gain": (0.0, 10.0),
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
        check_int_range("flatline_samples", self.flatline_samples, 1, FLATLINE_OFF_SAMPLES)
        check_int_range("supervisor_zones", self.supervisor_zones, 0,
                        2 * self.n_zones_per_half)
        check_int_range("allocation_min_zones_out", self.allocation_min_zones_out, 1,
                        2 * n)
        check_range("reading_max_K", self.reading_max_K, self.reading_min_K, 2000.0)
        for name in ("accommodation", "isolation", "sensor_check", "latency_compensation",
                     "end_cell_inference", "end_cell_thermocouples",
                     "duplex_thermocouples"):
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

    @cached_property
    def ties_end_cells(self) -> bool:
        """Whether the observer's end cells follow their neighbouring zones' learned
        disturbances: whenever it has disturbance states (the thermocouple check on,
        ``observer_disturbance_K > 0``), so that ``end_cell_inference`` can be switched
        during a run without a new observer."""
        return bool(self.sensor_check and self.observer_disturbance_K > 0.0)

    @cached_property
    def infers_end_cells(self) -> bool:
        """Whether the end cells are the observer's: ``end_cell_inference`` with the
        observer's ties (:attr:`ties_end_cells`; without them there is nothing to infer
        from, and the end cells stay equal to their neighbours)."""
        return bool(self.end_cell_inference and self.ties_end_cells)

    @cached_property
    def end_cell_source(self) -> int:
        """Where the end cells of the deflection estimate come from, the rule
        :func:`~turbineshell.core.sample.end_cells` applies: ``END_CELLS_MEASURED``
        with ``end_cell_thermocouples`` (a measurement beats an inference), else
        ``END_CELLS_OBSERVER`` when the observer infers them (:attr:`infers_end_cells`),
        else ``END_CELLS_NEIGHBOURS`` (each equal to its neighbouring zone, the paper)."""
        if self.end_cell_thermocouples:
            return END_CELLS_MEASURED
        return END_CELLS_OBSERVER if self.infers_end_cells else END_CELLS_NEIGHBOURS

    @cached_property
    def uses_end_cells(self) -> bool:
        """Whether the controller takes end-cell temperatures of its own (measured or
        inferred) rather than each equal to its neighbouring zone: the sample's
        ``inferring`` setting (:attr:`end_cell_source`)."""
        return self.end_cell_source != END_CELLS_NEIGHBOURS

    @cached_property
    def estimate_rows(self) -> np.ndarray:
        """The estimated deflection at each zone station and the mid-span (last) per
        kelvin of each zone reading (end cells equal to their neighbours), then per
        kelvin of the two end cells' differentials beyond that (node 0, node n + 1)
        [m/K], ``(n + 1, 2 n + 2)``, on the controller's model of the plant."""
        n = self.n_zones_per_half
        defl = controller_deflection(n)
        upper, lower = defl.nodes_from_zones(np.eye(2 * n), n)
        return np.hstack([defl.node_map @ (upper - lower), defl.node_map[:, [0, n + 1]]])

    @property
    def midspan_map(self) -> tuple[float, ...]:
        """The mid-span row of :attr:`estimate_rows` [m/K], ``(2 n + 2,)``."""
        return tuple(self.estimate_rows[-1].tolist())

    @cached_property
    def allocation_map(self) -> tuple[float, ...]:
        """The loop under lost authority as the sample takes it, ``(n (2 n + 2) + n,)``:
        per station ``j`` the row ``A_j`` whose product with the zone readings and the
        end cells' differentials beyond their neighbours is minus ``g_j = sum_s w_s
        S_sj e_s``, the descent of the weighted squared deflection errors in station
        ``j``'s differential [m/K per K], then ``q_j = sum_s w_s S_sj^2`` [m^2/K^2].
        ``S_sj`` is output ``s``'s estimated deflection per kelvin of station ``j``'s
        differential (upper zone ``+c``, lower ``-c``), ``e_s = -y_s``; the outputs are
        the zone stations (weight :attr:`allocation_station_weight`) and the mid-span
        (weight 1) of :attr:`estimate_rows`."""
        n = self.n_zones_per_half
        rows = self.estimate_rows
        weights = np.full(n + 1, self.allocation_station_weight)
        weights[-1] = 1.0
        lever = rows[:, :n] - rows[:, n:2 * n]  # S, (n + 1, n)
        descent = (lever * weights[:, None]).T @ rows  # (n, 2 n + 2)
        squares = weights @ lever ** 2
        return tuple(descent.ravel().tolist() + squares.tolist())

    @cached_property
    def allocation(self) -> tuple[float, float, float, int, tuple[float, ...]]:
        """``(rate_per_s, proportional, prediction_gain, min_zones_out, allocation_map)``:
        the outer loop under lost authority as the sample takes it
        (:attr:`allocation_rate_per_s`, :attr:`allocation_proportional`,
        :attr:`allocation_prediction_gain`, :attr:`allocation_min_zones_out`,
        :attr:`allocation_map`)."""
        return (self.allocation_rate_per_s, self.allocation_proportional,
                self.allocation_prediction_gain, self.allocation_min_zones_out,
                self.allocation_map)

    @property
    def blanket_check(self) -> tuple[float, float, int, int, tuple[float, float], float,
                                     float, float, float, int, float, int]:
        """``(check_K, learn_s, min_off_samples, max_off_samples, settle_K, ambient_K,
        share_min, share_max, watch_s, supervisor_zones, step_K, proof_samples)`` of the
        relaxed-blanket test and its supervisor
        (:func:`~turbineshell.core.sample.observer_test`): the mismatch that counts [K],
        the end of the learning [s], the samples off within which a blanket must settle
        to count as relaxed (:data:`BLANKET_RELAX_S`, :data:`BLANKET_RELAX_MAX_S`) [-],
        the settle to enter and to stay settled (:data:`BLANKET_SETTLE_K` both) [K],
        ambient [K], :data:`BLANKET_SHARE_RANGE` [-] and
        :data:`BLANKET_WATCH_S` [s], ``supervisor_zones`` [-] and the mismatch at a
        flag the supervisor counts, :data:`SUPERVISOR_STEP` times the threshold [K], and
        :attr:`proof_samples` (0: no proof tests). Set
        for noisy transmitters, the mismatch and the settle to stay widen by the noise's
        bound on the difference of two readings (the settle, a difference of two moves,
        by twice it), the settle to enter by :data:`SETTLE_SIGMAS` standard deviations
        of the noise of a move (:attr:`move_noise_K`), and a blanket must have been off
        :data:`BLANKET_RELAX_NOISY_S` before it counts: its decay must be below the
        wider settle by then; the watch lengthens with the threshold, so that a drift
        grows past it at the same rate."""
        relax_s = BLANKET_RELAX_NOISY_S if self.noise_bound_K > 0.0 else BLANKET_RELAX_S
        low = max(1, math.ceil(relax_s / self.sample_period_s - 1e-9))
        high = max(low, math.floor(BLANKET_RELAX_MAX_S / self.sample_period_s + 1e-9))
        check_K = self.blanket_check_K + self.noise_bound_K
        widen = 1.0
        if self.noise_bound_K > 0.0 and self.blanket_check_K > 0.0:
            widen = check_K / self.blanket_check_K
        return (check_K, self.blanket_learn_s, low, high,
                (BLANKET_SETTLE_K + SETTLE_SIGMAS * self.move_noise_K,
                 BLANKET_SETTLE_K + 2.0 * self.noise_bound_K),
                self.ambient_K, *BLANKET_SHARE_RANGE, BLANKET_WATCH_S * widen,
                self.supervisor_zones, SUPERVISOR_STEP * check_K, self.proof_samples)

    @property
    def proof_samples(self) -> int:
        """``blanket_proof_s`` in whole samples, through noisy transmitters only (0: no
        proof tests; else at least 1). On exact readings a blanket reads relaxed 5 min
        into a rest, and the tests only cost: `campaigns/paper.toml`'s lower losses x6
        / x7 from t = 0 rose from 24.3 / 27.4 % to 28.4 / 40.9 % with them, the busy
        heaters of the lossy half held off."""
        if self.blanket_proof_s <= 0.0 or self.noise_bound_K == 0.0:
            return 0
        return max(1, math.ceil(self.blanket_proof_s / self.sample_period_s - 1e-9))

    @property
    def move_noise_K(self) -> float:
        """The standard deviation of the transmitters' noise on a blanket's move against
        its element over one sample, a difference of two differences of readings [K]:
        ``2 sqrt(sigma^2 + q^2 / 12)`` (rounding as a uniform error of width ``q``)."""
        return 2.0 * math.hypot(self.transmitter_noise_K,
                                self.transmitter_resolution_K / math.sqrt(12.0))

    @property
    def noise_bound_K(self) -> float:
        """The most the transmitters' noise can move a difference of two readings [K]:
        ``2 sqrt(12) sigma + q`` (the draws are bounded by ``sqrt(12)``,
        ``rules.noise_normal``; rounding moves each reading by at most ``q / 2``)."""
        return 2.0 * math.sqrt(12.0) * self.transmitter_noise_K + self.transmitter_resolution_K

    @property
    def pair_K(self) -> float:
        """The most a duplex thermocouple's two healthy elements differ [K]:
        :data:`PAIR_K` (their junctions' and transmitters' tolerance) plus
        :attr:`noise_bound_K` (a difference of two readings); beyond it for
        ``residual_persistence`` samples running the pair stands apart."""
        return PAIR_K + self.noise_bound_K

    @property
    def check_jump_threshold_K(self) -> tuple[float, ...]:
        """The jump thresholds the check applies [K]: ``jump_threshold_K`` (set on exact
        readings) plus :attr:`noise_bound_K`."""
        return tuple(t + self.noise_bound_K for t in self.jump_threshold_K)

    @property
    def check_flatline_samples(self) -> int:
        """The flatline test's samples under the transmitters' noise [-]: at least
        ``flatline_samples``, and enough that a live reading repeats that often by
        chance less than once in 1e12 samples (a campaign of 10^4 cooldowns reads some
        4e9 samples; at 1e-9, 1000 five-failed scenarios of campaigns/paper.toml flagged
        one live thermocouple); the chance that two successive quantised
        noisy readings of a still signal are equal is about ``q / (2 sqrt(pi) sigma)``.
        Quantised without noise (or with less than ``q / 3.6`` of it) a still signal
        repeats for ever: the test is then off (the largest count)."""
        q, sigma = self.transmitter_resolution_K, self.transmitter_noise_K
        if q == 0.0:
            return self.flatline_samples
        repeat = q / (2.0 * math.sqrt(math.pi) * sigma) if sigma > 0.0 else 1.0
        if repeat >= 1.0:
            return FLATLINE_OFF_SAMPLES
        return max(self.flatline_samples, 1 + math.ceil(math.log(1e-12) / math.log(repeat)))

    @property
    def blanket_cutout(self) -> bool:
        """Whether the over-temperature cutout acts (``blanket_limit_K`` below
        :data:`BLANKET_LIMIT_OFF_K`)."""
        return self.blanket_limit_K < BLANKET_LIMIT_OFF_K

    @property
    def blanket_failsafe(self) -> tuple[float, float, float, int, float]:
        """``(reading_min_K, reading_max_K, flatline_K, flatline_samples, rise_min_K)`` of
        the cutout's fail-safe (:func:`~turbineshell.core.rules.blanket_implausible`, with
        the cutout and accommodation): the zone thermocouples' plausible range and
        flatline test, and the least rise of a blanket whose heater has just started
        [K], :data:`BLANKET_RISE_SHARE` of the nominal blanket's
        ``(P / G_c)(1 - exp(-T G_c / C_b))``."""
        _, rise_limit, _, decay = self.blanket_heat
        return (self.reading_min_K, self.reading_max_K, self.flatline_K,
                self.check_flatline_samples,
                BLANKET_RISE_SHARE * rise_limit * (1.0 - decay))

    @cached_property
    def blanket_heat(self) -> tuple[tuple[float, float], float, tuple[float, float], float]:
        """``(shares, rise_limit_K, pulses_K, decay)`` of the controller's model of the
        plant (the nominal ``d11``, as the observer's): the blanket-to-element heat
        capacity ratio of an upper and a lower zone [-], the full-power rise of a healthy
        blanket over its element ``P / G_c`` [K], one sample period of heater power in an
        upper and a lower element ``P T / C_e`` [K], and what remains of a blanket's rise
        after one sample, ``exp(-T G_c / C_b)`` [-]
        (:func:`~turbineshell.core.rules.committed_temperature`)."""
        p = nominal_plant(self.n_zones_per_half)
        zones = StateLayout(self.n_zones_per_half).zone_nodes
        heat = heat_capacities(p)
        capacities = (float(heat[zones[0]]), float(heat[zones[-1]]))  # upper, lower element
        shares = tuple(p.blanket_heat_capacity_J_per_K / c for c in capacities)
        pulses = tuple(p.heater_power_W * self.sample_period_s / c for c in capacities)
        g = p.blanket_contact_conductance_W_per_K
        decay = math.exp(-self.sample_period_s * g / p.blanket_heat_capacity_J_per_K)
        return shares, p.heater_power_W / g, pulses, decay


@lru_cache(maxsize=8)
def controller_deflection(n_zones_per_half: int) -> DeflectionModel:
    """The deflection model of the controller's plant (the estimator's), once per ``n``.

    Parameters
    ----------
    n_zones_per_half : int
        Zones per half ``n`` [-].
    """
    return DeflectionModel(nominal_plant(n_zones_per_half))
