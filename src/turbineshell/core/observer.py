r"""Model-based observer of the shell temperatures, and the thermocouple check built on it.

The controller's model of the plant is the core's own thermal network
(:mod:`turbineshell.core.thermal`) for the nominal plant, its 45 temperature states
(24 shell nodes, 20 blankets, the rotor) discretised exactly over the controller's
sample period ``T``:

.. math::

    x_{k} = \Phi x_{k-1} + \Gamma [P u_{k-1}; 1], \qquad y_k = C x_k + v_k

optionally augmented with one constant disturbance per zone (``d_z`` [K per
sample] into the element under zone ``z``: what the nominal model gets wrong there,
e.g. the zone's own contact and loss variability), which the filter learns while the
thermocouple is healthy and keeps once it is flagged, so that the estimate that
replaces a lost thermocouple carries what was learned of its zone.
``u`` is whether each heater drew power over the last step (the power feedback, so a
failed heater or a stuck relay does not mislead it), ``y`` the 20 zone thermocouples
(``C`` picks the element under each zone). The observer is the steady-state Kalman
filter of that model: process noise ``q`` [K] per sample on every temperature (it
stands for what the nominal model gets wrong: component variability), sensor noise
``r`` [K] per thermocouple. At each sample:

1. predict ``x^- = \Phi x + \Gamma [P u; 1]`` (at the first sample: the nominal
   hot-shutdown state, which the controller knows);
2. the residual of every thermocouple is its innovation ``e = y - C x^-`` [K];
3. update ``x = x^- + L (m \circ e)``, with ``m`` zero for the *suspect*
   thermocouples: flagged, over their level threshold or unmoved since the last
   sample (innovation gating). A suspect reading does not move the estimate, and the controller uses
   the estimate ``C x`` in its place.

A thermocouple is flagged (latched) when its reading leaves the plausible range
``[reading_min_K, reading_max_K]`` (an open circuit reads up-scale), when its
residual jumps by more than its jump threshold from one sample to the next (a step
fault: no plant fault moves a zone that fast against the model), when ``|e|``
exceeds its level threshold at ``persistence`` consecutive samples, or when the reading
has not moved by more than ``flatline_K`` for ``flatline_samples`` samples running
(a frozen transmitter; a live signal always moves, by its noise at least: with
``flatline_K = 0`` this presumes a resolution finer than the signal's motion over
a sample, so a quantised transmitter needs ``flatline_K`` at its resolution). The
thresholds come from the residuals of the nominal study under component variability
(``python -m orchestration.analysis.sensors thresholds``), so the nominal study has
no false alarm by construction of the margin, and the campaign counts them.

Each rule is written once: the array functions here are used by the controller FMU
and the in-process loop, and the campaign kernel runs the same matrices
(:func:`observer_design`) with the same update order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_discrete_are

from .parameters import HotShutdownProfile, PlantConditions, ShellParameters
from .sample import observer_test, relearn, run_by_run, substitute
from .thermal import (
    StateLayout,
    ThermalModel,
    conductances,
    continuous_system,
    discretise,
    heat_capacities,
)


@dataclass(frozen=True)
class ObserverDesign:
    """The steady-state Kalman filter of the nominal thermal model at one sample period.

    Attributes
    ----------
    phi : ndarray, shape (nT, nT)
        State transition over one sample [-].
    gamma : ndarray, shape (nT, 2 n + 1)
        Input matrix over one sample: heater on/off (rated power included) [K] and the
        constant ambient input [K].
    c : ndarray of int, shape (2 n,)
        State index of the shell element under each zone thermocouple.
    gain : ndarray, shape (nT, 2 n)
        Kalman gain L [-] (posterior update from the innovations).
    initial : ndarray, shape (nT,)
        Nominal hot-shutdown temperatures [K]: the first prediction.
    prior_covariance : ndarray, shape (nT, nT)
        Steady-state prior error covariance [K^2] (from the DARE).
    """

    phi: np.ndarray
    gamma: np.ndarray
    c: np.ndarray
    gain: np.ndarray
    initial: np.ndarray
    prior_covariance: np.ndarray

    @property
    def n_states(self) -> int:
        """Temperature states of the model."""
        return self.phi.shape[0]


def nominal_model(params: ShellParameters, sample_period_s: float):
    """``(Phi, Gamma, zone_nodes)`` of the nominal plant's temperatures over one sample
    (the energy accumulators dropped).

    Parameters
    ----------
    params : ShellParameters
    sample_period_s : float
        The sample period [s].
    """
    lay = StateLayout(params.n_zones_per_half)
    nT = lay.n_temperatures
    A, B = continuous_system(params, PlantConditions(n_zones=lay.n_zones))
    phi, gamma = discretise(A[:nT, :nT], B[:nT], sample_period_s)
    return phi, gamma, lay.zone_nodes


def kalman_gain(phi: np.ndarray, c_rows: np.ndarray, q_K, r_K: float):
    """``(L, P)``: the steady-state Kalman gain [-] and prior covariance [K^2] of
    ``x+ = Phi x + w``, ``y = x[c_rows] + v`` with ``w ~ N(0, diag(q^2))`` (``q`` a
    scalar or one value per state [K]) and ``v ~ N(0, r^2 I)``.

    Parameters
    ----------
    phi : ndarray, shape (nT, nT)
        State transition over one sample [-].
    c_rows : sequence of int
        The states measured.
    q_K : float or ndarray, shape (nT,)
        Process noise standard deviation [K].
    r_K : float
        Measurement noise standard deviation [K].
    """
    nT, m = phi.shape[0], len(c_rows)
    C = np.zeros((m, nT))
    C[np.arange(m), c_rows] = 1.0
    q = np.broadcast_to(np.asarray(q_K, float), (nT,))
    P = solve_discrete_are(phi.T, C.T, np.diag(q**2), r_K**2 * np.eye(m))
    S = C @ P @ C.T + r_K**2 * np.eye(m)
    return np.linalg.solve(S, C @ P).T, P


def end_cell_ties(params: ShellParameters) -> tuple[tuple[int, int, float], ...]:
    """``((end cell state, zone, share), ...)``: each unheated end half-cell takes its
    neighbouring zone's disturbance times ``share`` (upper node 0 zone 1, upper node
    n + 1 zone n, lower node 0 zone n + 1, lower node n + 1 zone 2 n; zones from 0).

    The share is what a change of the half's losses does to the end cell against its
    neighbour, from the nominal conductances alone: a disturbance per sample is a heat
    flow over a heat capacity, and a loss factor scales the end cell's loss
    conductance to ambient ``g_end`` as it scales the zone's, through its blanket,
    ``g_z``; so ``share = (g_end / C_end) / (g_z / C_z)`` (the temperatures above
    ambient taken equal).

    Parameters
    ----------
    params : ShellParameters
    """
    lay = StateLayout(params.n_zones_per_half)
    n = params.n_zones_per_half
    _, g_amb = conductances(params, PlantConditions(n_zones=lay.n_zones))
    cap = heat_capacities(params)
    ties = []
    for end, zone in zip(lay.end_cells.tolist(), (0, n - 1, n, 2 * n - 1), strict=True):
        element, blanket = lay.zone_nodes[zone], lay.blankets.start + zone
        ties.append((end, zone, float((g_amb[end] / cap[end])
                                      / (g_amb[blanket] / cap[element]))))
    return tuple(ties)


def with_disturbances(phi: np.ndarray, gamma: np.ndarray, c: np.ndarray, ties=()):
    """``(Phi, Gamma, c)`` of the model augmented with one constant disturbance per
    zone thermocouple: ``d_z`` [K per sample] added to the element under zone ``z`` at
    every sample, ``d+ = d`` (a random walk in the filter); with ``ties``, also
    ``share d_z`` to the unmeasured state each names (:func:`end_cell_ties`).

    Parameters
    ----------
    phi : ndarray, shape (nT, nT)
        State transition over one sample [-].
    gamma : ndarray, shape (nT, n_inputs)
        Input map over one sample.
    c : ndarray of int
        The element under each zone thermocouple (the measured states).
    ties : sequence of (int, int, float)
        ``(state, zone, share)``: the state takes ``share`` of zone ``zone``'s disturbance.
    """
    nT, m = phi.shape[0], len(c)
    phi_a = np.zeros((nT + m, nT + m))
    phi_a[:nT, :nT] = phi
    phi_a[nT:, nT:] = np.eye(m)
    phi_a[c, nT + np.arange(m)] = 1.0
    for state, zone, share in ties:
        phi_a[state, nT + zone] = share
    gamma_a = np.zeros((nT + m, gamma.shape[1]))
    gamma_a[:nT] = gamma
    return phi_a, gamma_a, c


@lru_cache(maxsize=16)
def observer_design(params: ShellParameters, profile: HotShutdownProfile,
                    sample_period_s: float, q_K: float, r_K: float,
                    q_disturbance_K: float = 0.0, end_ties: bool = False) -> ObserverDesign:
    """The observer of :mod:`this module <turbineshell.core.observer>` (cached: one
    design per parameter set); with ``q_disturbance_K > 0`` the model carries a
    disturbance per zone (:func:`with_disturbances`) with that process noise [K per
    sample], learned while the zone's thermocouple is healthy and kept once it is
    flagged; with ``end_ties`` the end cells take their neighbours' disturbances
    (:func:`end_cell_ties`), so that their estimates follow what is learned."""
    phi, gamma, c = nominal_model(params, sample_period_s)
    nT = phi.shape[0]
    initial = ThermalModel(params).initial_state(profile)[:nT, 0]
    q = np.full(nT, q_K)
    if end_ties and q_disturbance_K <= 0.0:
        raise ValueError("end_ties needs disturbance states: q_disturbance_K > 0")
    if q_disturbance_K > 0.0:
        ties = end_cell_ties(params) if end_ties else ()
        phi, gamma, c = with_disturbances(phi, gamma, c, ties)
        q = np.concatenate([q, np.full(len(c), q_disturbance_K)])
        initial = np.concatenate([initial, np.zeros(len(c))])
    gain, P = kalman_gain(phi, c, q, r_K)
    for a in (phi, gamma, gain, initial, P):
        a.setflags(write=False)
    return ObserverDesign(phi, gamma, c, gain, initial, P)


class ThermocoupleCheck:
    """The observer and the per-thermocouple residual test of a batch of runs.

    Parameters
    ----------
    design : ObserverDesign
    thresholds_K : ndarray, shape (2 n,)
        Residual threshold of each thermocouple [K].
    persistence : int
        Consecutive samples over the threshold that flag a thermocouple [-].
    reading_min_K, reading_max_K : float
        Plausible range of a reading [K]; outside, it is flagged at once.
    n_runs : int
    flatline_K : float
        A reading that moves by no more than this from one sample to the next [K] ...
    flatline_samples : int
        ... for this many samples running is frozen, and flagged [-].
    jumps_K : ndarray, shape (2 n,)
        A residual that changes by more than this from one sample to the next is
        flagged at once (a step fault) [K].
    sample_period_s : float
        The period the design is discretised at [s]: :meth:`update` predicts once per
        period elapsed since the last sample (its ``time_s``).
    blanket_check : tuple, optional
        The relaxed-blanket test's settings, ``ControllerParameters.blanket_check``'s
        tuple (default :data:`BLANKET_CHECK_OFF`: off).
    pair_K : float, default 1000
        Duplex thermocouples: the most their two elements differ while both are
        healthy [K] (``ControllerParameters.pair_K``; read only where :meth:`update`
        gets the second elements).

    Attributes
    ----------
    estimate_K : ndarray, shape (nT, n_runs)
        Posterior state estimate of the last sample [K].
    residual_K : ndarray, shape (2 n, n_runs)
        Innovations of the last sample [K].
    residual_max_K : ndarray, shape (2 n, n_runs)
        Largest ``|residual|`` so far [K] (how close the run came to a level flag).
    jump_max_K : ndarray, shape (2 n, n_runs)
        Largest change of the residual between samples so far [K] (the residual
        before the first sample counts as 0).
    flagged : ndarray of bool, shape (2 n, n_runs)
        Latched thermocouple faults.
    suspect : ndarray of bool, shape (2 n, n_runs)
        Flagged, or over the threshold at the last sample: replaced by the estimate.
    detection_time_s : ndarray, shape (2 n, n_runs)
        Time of the sample that flagged each thermocouple [s] (NaN: none).
    mismatch_max_K : ndarray, shape (2 n, n_runs)
        Largest relaxed-blanket mismatch so far [K] (how close the zone came to a
        drift flag; ``rules.relaxed_mismatch``).
    blanket_blamed : ndarray of bool, shape (2 n, n_runs)
        Zones whose blanket thermocouple the relaxed-blanket test blames (latched: its
        learnt share implausible, or a mismatch that did not grow after its flag).
    pair : ndarray of int, shape (2 n, n_runs)
        Each duplex thermocouple's state (``sample.PAIR_*``: agreeing, apart, element
        a out, element b out; 0 without duplex thermocouples).
    off_samples, settled, blanket_before_K, share_sum, share_count, mismatch : ndarray
        The relaxed-blanket test's states (:func:`~turbineshell.core.sample.observer_test`).
    """

    #: The attributes that change from sample to sample (what an FMU state must hold;
    #: the thresholds and tests follow from the parameters, the matrices from the design).
    STATE_FIELDS = ("estimate_K", "residual_K", "residual_max_K", "jump_max_K", "over",
                    "flat", "previous_K", "flagged", "suspect", "detection_time_s",
                    "off_samples", "settled", "blanket_before_K", "share_sum", "share_count",
                    "mismatch", "mismatch_max_K", "blanket_blamed", "flag_mismatch_K",
                    "mismatch_growing", "safe_mode", "safe_time_s", "learn_from_s",
                    "relearnt_time_s", "jump_grace", "blanket_unread", "pair", "pair_count",
                    "_started", "_last_time_s")
    #: The relaxed-blanket test switched off (and no supervisor).
    BLANKET_CHECK_OFF = (1000.0, 0.0, 1, 1, (0.0, 0.0), 298.15, -1.0, 1.0, 0.0, 0, 0.0, 0)

    def __init__(self, design: ObserverDesign, thresholds_K, persistence: int,
                 reading_min_K: float, reading_max_K: float, n_runs: int = 1,
                 flatline_K: float = 0.0, flatline_samples: int = 10, jumps_K=1000.0,
                 sample_period_s: float = 60.0, blanket_check=None, pair_K: float = 1000.0):
        self.design = design
        self.sample_period_s = sample_period_s
        m = len(design.c)
        self.retune(thresholds_K, persistence, reading_min_K, reading_max_K, flatline_K,
                    flatline_samples, jumps_K, blanket_check, pair_K)
        self.estimate_K = np.repeat(design.initial[:, None], n_runs, axis=1)
        self.residual_K = np.zeros((m, n_runs))
        self.residual_max_K = np.zeros((m, n_runs))
        self.jump_max_K = np.zeros((m, n_runs))
        self.over = np.zeros((m, n_runs), np.int64)
        self.flat = np.zeros((m, n_runs), np.int64)
        self.previous_K = np.full((m, n_runs), np.nan)  # no sample yet: nothing is flat
        self.flagged = np.zeros((m, n_runs), bool)
        self.suspect = np.zeros((m, n_runs), bool)
        self.detection_time_s = np.full((m, n_runs), np.nan)
        # the relaxed-blanket test: samples off, the blanket before, the shares learnt
        # and the relaxed samples running over its threshold
        self.off_samples = np.zeros((m, n_runs), np.int64)
        self.settled = np.zeros((m, n_runs), np.int64)
        self.blanket_before_K = np.full((m, n_runs), np.nan)
        self.share_sum = np.zeros((m, n_runs))
        self.share_count = np.zeros((m, n_runs), np.int64)
        self.mismatch = np.zeros((m, n_runs), np.int64)
        self.mismatch_max_K = np.zeros((m, n_runs))
        self.blanket_blamed = np.zeros((m, n_runs), bool)
        #: the relaxed mismatch when it flagged the zone [K] (NaN: not so flagged), and
        #: whether it has grown since (a zone thermocouple's drift: the blanket stands in)
        self.flag_mismatch_K = np.full((m, n_runs), np.nan)
        self.mismatch_growing = np.zeros((m, n_runs), bool)
        #: the supervisor's latched safe mode per run, and when it latched [s] (NaN: never)
        self.safe_mode = np.zeros((1, n_runs), bool)
        self.safe_time_s = np.full((1, n_runs), np.nan)
        #: when the present learning of the relaxed shares started [s], and when the
        #: supervisor last had them learnt anew [s] (NaN: never)
        self.learn_from_s = np.zeros((1, n_runs))
        self.relearnt_time_s = np.full((1, n_runs), np.nan)
        #: samples left without a jump test for zones the supervisor released
        self.jump_grace = np.zeros((m, n_runs), np.int64)
        #: samples since each zone's blanket last read relaxed (the proof test's clock)
        self.blanket_unread = np.zeros((m, n_runs), np.int64)
        #: each duplex thermocouple's state (PAIR_*) and its samples apart or told
        self.pair = np.zeros((m, n_runs), np.int64)
        self.pair_count = np.zeros((m, n_runs), np.int64)
        self._started = False
        self._last_time_s = np.nan
        self._gamma_heat = np.ascontiguousarray(design.gamma[:, :m])
        self._gamma_ambient = np.ascontiguousarray(design.gamma[:, m:])

    def _periods_since(self, time_s: float) -> int:
        """Whole sample periods from the last sample to ``time_s`` (1 if either time is
        unknown, as in a caller that samples every period)."""
        if not (math.isfinite(time_s) and math.isfinite(self._last_time_s)):
            return 1
        return max(1, int(round((time_s - self._last_time_s) / self.sample_period_s)))

    def retune(self, thresholds_K, persistence: int, reading_min_K: float,
               reading_max_K: float, flatline_K: float = 0.0,
               flatline_samples: int = 10, jumps_K=1000.0, blanket_check=None,
               pair_K: float = 1000.0) -> None:
        """New thresholds [K], persistence, plausible range [K], flatline, jump,
        relaxed-blanket and duplex tests; the estimate, the shares learnt and the latched
        flags are kept.

        Parameters
        ----------
        thresholds_K, persistence, reading_min_K, reading_max_K, flatline_K, \
flatline_samples, jumps_K, blanket_check, pair_K
            As for the constructor.
        """
        self.pair_K = float(pair_K)
        m = len(self.design.c)
        self.thresholds_K = np.broadcast_to(np.asarray(thresholds_K, float), (m,))[:, None]
        self.jumps_K = np.broadcast_to(np.asarray(jumps_K, float), (m,))[:, None]
        self.persistence = int(persistence)
        self.reading_min_K, self.reading_max_K = reading_min_K, reading_max_K
        self.flatline_K, self.flatline_samples = flatline_K, int(flatline_samples)
        check, learn_s, low, high, settle_K, ambient_K, share_min, share_max, watch_s, \
            supervisor_zones, step_K, proof_samples = (
                self.BLANKET_CHECK_OFF if blanket_check is None else blanket_check)
        self.blanket_check = (float(check), float(learn_s), int(low), int(high),
                              (float(settle_K[0]), float(settle_K[1])),
                              float(ambient_K), float(share_min),
                              float(share_max), float(watch_s), int(supervisor_zones),
                              float(step_K), int(proof_samples))

    def reset_supervisor(self, time_s: float) -> None:
        """The explicit reset of the supervisor (every run): the safe mode left, the
        relaxed-blanket flags not blamed on their blankets released and the shares
        learnt anew (``sample.relearn``), the supervisor re-armed; the times of its last
        actions stay in :attr:`safe_time_s` and :attr:`relearnt_time_s`.

        Parameters
        ----------
        time_s : float
            Time of the reset [s]: the new learning starts there.
        """
        self.safe_mode = np.zeros_like(self.safe_mode)
        self.flagged = self.flagged.copy()
        run_by_run(relearn, (self.flagged, self.flag_mismatch_K, self.mismatch_growing,
                             self.blanket_blamed, self.detection_time_s, self.share_sum,
                             self.share_count, self.mismatch, self.learn_from_s,
                             self.jump_grace), (),
                   float(time_s))

    def update(self, readings_K: np.ndarray, drawing: np.ndarray, time_s: float,
               blanket_K: np.ndarray | None = None,
               fault_kind: np.ndarray | None = None,
               second_K: np.ndarray | None = None) -> np.ndarray:
        """One sample: predict, test, update; return the readings with every suspect
        thermocouple (flagged, or over its threshold at this sample) replaced by the
        observer's estimate [K], shape ``(2 n, n_runs)``.

        Parameters
        ----------
        readings_K : ndarray, shape (2 n, n_runs)
            The zone thermocouples' readings [K].
        drawing : ndarray of bool, shape (2 n, n_runs)
            The heater power feedback over the last step.
        time_s : float
            Time of the sample [s] (NaN: one period after the last).
        blanket_K : ndarray, shape (2 n, n_runs), optional
            The blanket thermocouples [K], for the relaxed-blanket test (none: idle).
        fault_kind : ndarray of int, shape (2 n, n_runs), optional
            The controller's latched faults (``FAULT_*``; none: no fault): a zone whose
            blanket thermocouple is latched implausible takes no relaxed test.
        second_K : ndarray, shape (2 n, n_runs), optional
            Duplex thermocouples: the second elements' readings [K] (``readings_K`` the
            first's); none: single elements.
        """
        d = self.design
        if self._started:
            # the heaters' part of the input (the power feedback), then the ambient's
            inputs = self._gamma_heat @ drawing + self._gamma_ambient
            prior = self.estimate_K
            # one prediction per sample period since the last sample: a host whose
            # communication step is longer than the period samples less often, and the
            # model must still cover the time (the power feedback held over it)
            for _ in range(self._periods_since(time_s)):
                prior = d.phi @ prior + inputs
        else:
            prior = self.estimate_K
            self._started = True
        self._last_time_s = time_s
        readings_K = np.asarray(readings_K, float)
        innovation = np.zeros_like(readings_K)
        # the states the test updates; new arrays for what callers may hold on to
        self.flagged, self.suspect = self.flagged.copy(), self.suspect.copy()
        self.residual_K = self.residual_K.copy()
        states = (self.residual_K, self.residual_max_K, self.jump_max_K, self.over,
                  self.flat, self.previous_K, self.flagged, self.suspect,
                  self.detection_time_s, innovation, self.off_samples, self.settled,
                  self.blanket_before_K, self.share_sum, self.share_count, self.mismatch,
                  self.mismatch_max_K, self.blanket_blamed, self.flag_mismatch_K,
                  self.mismatch_growing, self.safe_mode, self.safe_time_s,
                  self.learn_from_s, self.relearnt_time_s, self.jump_grace,
                  self.blanket_unread, self.pair, self.pair_count)
        settings = (self.thresholds_K[:, 0].tolist(), self.jumps_K[:, 0].tolist(),
                    self.persistence, self.flatline_K, self.flatline_samples,
                    self.reading_min_K, self.reading_max_K, *self.blanket_check,
                    self.pair_K)
        blanket = (np.full_like(readings_K, np.nan) if blanket_K is None
                   else np.broadcast_to(np.asarray(blanket_K, float), readings_K.shape))
        feedback = np.broadcast_to(np.asarray(drawing, bool), readings_K.shape)
        kind = (np.zeros(readings_K.shape, np.int8) if fault_kind is None
                else np.broadcast_to(np.asarray(fault_kind), readings_K.shape))
        second = (np.full_like(readings_K, np.nan) if second_K is None
                  else np.broadcast_to(np.asarray(second_K, float), readings_K.shape))
        run_by_run(observer_test, states, (readings_K, prior[d.c], blanket, feedback, kind,
                                           second), settings, time_s)
        self.estimate_K = prior + d.gain @ innovation
        used = np.empty_like(readings_K)
        run_by_run(substitute, (used,), (self.previous_K, self.estimate_K, self.suspect),
                   d.c.tolist())
        return used


__all__ = ["ObserverDesign", "ThermocoupleCheck", "kalman_gain", "nominal_model",
           "observer_design"]
