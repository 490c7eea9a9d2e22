"""Thermocouple faults: what the controller and the deflection estimator read.

A sensor fault changes what is *read*, not the plant: it sits between the plant's
temperatures and the components that read them. A zone has two thermocouples: the zone
thermocouple on the shell (read by the controller's relays and observer and by the
deflection estimator) and the blanket thermocouple (read by the controller's
over-temperature cutout, its relaxed-blanket test and its count of the heat held in
the blanket). A batch's faults hold one row per thermocouple: zones 1..2n, then the
blankets of zones 1..2n; with duplex thermocouples (``duplex``) a third block, the
second elements of the zones' duplex thermocouples (the first elements are the zone
thermocouples' rows). Modes, per thermocouple and run:

======  ==========  ==============================================================
 code    kind        reading from the onset step on
======  ==========  ==============================================================
 0       healthy     the element temperature
 1       open        :data:`TC_OPEN_READING_K`: an open circuit drives the
                     transmitter up-scale (burnout detection, as thermocouple
                     transmitters commonly do), to its full scale
 2       stuck       frozen at the reading of the onset step
 3       offset      ``true + bias + drift * (t - t_onset)`` (``tc_bias``,
                     ``tc_drift``)
======  ==========  ==============================================================

The reading is :func:`turbineshell.core.rules.thermocouple_reading`, the one rule the
FMU master, the in-process loop and the campaign kernel call. With :class:`SensorNoise`
(off by default) the transmitter adds noise and quantises
(:func:`turbineshell.core.rules.transmitted`; an open circuit still reads full scale and
a stuck output repeats its last noisy reading), its draws a counter-based stream of the run's
seed, the step and the thermocouple (:func:`turbineshell.core.rules.noise_normal`), so
the three engines still agree bit for bit. The onset is the first
communication step at or after the fault's onset time, and the time since the onset
is counted in whole steps, so all three agree bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rules
from .units import celsius_to_kelvin
from .validation import check_range

#: Reading of an open thermocouple [K]: up-scale burnout to 1200 degC, the full scale of
#: a 0..1200 degC type K transmitter (inside the FMUs' accepted 200..1500 K).
TC_OPEN_READING_K = celsius_to_kelvin(1200.0)
TC_HEALTHY, TC_OPEN, TC_STUCK, TC_OFFSET = 0, 1, 2, 3
TC_MODE_NAMES = {TC_OPEN: "open", TC_STUCK: "stuck", TC_OFFSET: "offset"}
#: Allowed noise standard deviation [K] and quantisation step [K] of a transmitter.
NOISE_RANGE_K = (0.0, 10.0)
RESOLUTION_RANGE_K = (0.0, 10.0)
#: Allowed bias [K] and drift [K/s] of an offset fault.
BIAS_RANGE_K = (-500.0, 500.0)
DRIFT_RANGE_K_PER_S = (-100.0 / 3600.0, 100.0 / 3600.0)


@dataclass(frozen=True)
class SensorFaults:
    """Thermocouple faults of a batch: one entry per zone and run.

    Parameters
    ----------
    mode : ndarray of int, shape (4 n, n_runs) or (6 n, n_runs)
        ``TC_HEALTHY``, ``TC_OPEN``, ``TC_STUCK`` or ``TC_OFFSET``: rows ``0 .. 2 n - 1``
        the zone thermocouples of zones 1..2n (a duplex thermocouple's first element),
        rows ``2 n .. 4 n - 1`` their blankets', with ``duplex`` rows ``4 n .. 6 n - 1``
        the duplex thermocouples' second elements.
    onset_step : ndarray of int, shape as ``mode``
        First communication step of the fault (>= 0).
    bias_K : ndarray, shape as ``mode``
        Offset at the onset [K] (``TC_OFFSET``).
    drift_K_per_s : ndarray, shape as ``mode``
        Growth of the offset [K/s] (``TC_OFFSET``).
    duplex : bool, default False
        Whether the rows hold the second elements too.
    """

    mode: np.ndarray
    onset_step: np.ndarray
    bias_K: np.ndarray
    drift_K_per_s: np.ndarray
    duplex: bool = False

    def __post_init__(self):
        shape = np.shape(self.mode)
        blocks = 3 if self.duplex else 2
        for name in ("mode", "onset_step", "bias_K", "drift_K_per_s"):
            value = np.asarray(getattr(self, name), int if name in ("mode", "onset_step")
                               else float)
            if value.shape != shape or value.ndim != 2 or shape[0] % blocks:
                raise ValueError(
                    f"{name} has shape {value.shape}: expected {shape}, ({2 * blocks} n, "
                    "n_runs): the zone thermocouples, the blankets'"
                    + (", the second elements'" if self.duplex else ""))
            object.__setattr__(self, name, value)
        object.__setattr__(self, "duplex", bool(self.duplex))
        bad = ~np.isin(self.mode, list(TC_MODE_NAMES) + [TC_HEALTHY])
        if bad.any():
            raise ValueError(f"mode = {int(self.mode[bad][0])} is not a thermocouple mode: valid "
                             "are 0 healthy, 1 open, 2 stuck, 3 offset")
        if (self.onset_step < 0).any():
            raise ValueError(f"onset_step = {self.onset_step.min()} must be >= 0")
        check_range("bias_K", float(np.abs(self.bias_K).max(initial=0.0)), 0.0,
                    BIAS_RANGE_K[1])
        check_range("drift_K_per_s", float(np.abs(self.drift_K_per_s).max(initial=0.0)), 0.0,
                    DRIFT_RANGE_K_PER_S[1])

    @classmethod
    def healthy(cls, n_zones: int, n_runs: int = 1, duplex: bool = False) -> SensorFaults:
        """No thermocouple fault (``2 n_zones`` thermocouples: the zones', the blankets';
        ``3 n_zones`` with ``duplex``).

        Parameters
        ----------
        n_zones : int
            Zones of both halves, ``2 n``.
        n_runs : int, default 1
        duplex : bool, default False
            With the duplex thermocouples' second elements.
        """
        zeros = np.zeros(((3 if duplex else 2) * n_zones, n_runs))
        return cls(zeros.astype(int), zeros.astype(int), zeros, zeros, duplex)

    def columns(self, runs) -> SensorFaults:
        """The faults of the runs ``runs``.

        Parameters
        ----------
        runs : slice or ndarray of int
            Columns to take.
        """
        return SensorFaults(self.mode[:, runs], self.onset_step[:, runs], self.bias_K[:, runs],
                            self.drift_K_per_s[:, runs], self.duplex)

    def with_second_elements(self) -> SensorFaults:
        """These faults with the duplex thermocouples' second elements (healthy where
        they have none)."""
        if self.duplex:
            return self
        healthy = np.zeros((self.n_zones, self.mode.shape[1]))  # TC_HEALTHY, no offset
        return SensorFaults(*(np.concatenate([a, healthy.astype(a.dtype)]) for a in (
            self.mode, self.onset_step, self.bias_K, self.drift_K_per_s)), duplex=True)

    @property
    def any(self) -> bool:
        """Whether any thermocouple is faulty."""
        return bool((self.mode != TC_HEALTHY).any())

    @property
    def n_zones(self) -> int:
        """Zones of both halves, ``2 n`` (half the thermocouples, a third with
        ``duplex``)."""
        return self.mode.shape[0] // (3 if self.duplex else 2)

    @property
    def zone_mode(self) -> np.ndarray:
        """The zone thermocouples' modes, ``(2 n, n_runs)``."""
        return self.mode[: self.n_zones]

    @property
    def blanket_mode(self) -> np.ndarray:
        """The blanket thermocouples' modes, ``(2 n, n_runs)``."""
        return self.mode[self.n_zones: 2 * self.n_zones]

    @property
    def second_mode(self) -> np.ndarray:
        """The duplex thermocouples' second elements' modes, ``(2 n, n_runs)`` (none
        without ``duplex``: ``(0, n_runs)``)."""
        return self.mode[2 * self.n_zones:]


@dataclass(frozen=True)
class SensorNoise:
    """Measurement noise and quantisation of every thermocouple (zone and blanket).

    Parameters
    ----------
    sigma_K : float, default 0
        Standard deviation of the noise [K] (0: none).
    resolution_K : float, default 0
        Quantisation step of the transmitters [K] (0: none).
    seeds : ndarray of int, shape (n_runs,), default (0,)
        Each run's seed of the counter-based stream (>= 0, below 2**63).
    """

    sigma_K: float = 0.0
    resolution_K: float = 0.0
    seeds: np.ndarray = (0,)

    def __post_init__(self):
        check_range("sigma_K", self.sigma_K, *NOISE_RANGE_K)
        check_range("resolution_K", self.resolution_K, *RESOLUTION_RANGE_K)
        seeds = np.atleast_1d(np.asarray(self.seeds))
        if seeds.ndim != 1 or not np.issubdtype(seeds.dtype, np.integer):
            raise ValueError(f"seeds = {self.seeds!r} must be integers, one per run")
        if (seeds < 0).any():
            raise ValueError(f"seeds: {int(seeds.min())} is negative: seeds are 0 .. 2**63 - 1")
        object.__setattr__(self, "seeds", seeds.astype(np.int64))

    @property
    def on(self) -> bool:
        """Whether the readings are noisy or quantised."""
        return self.sigma_K > 0.0 or self.resolution_K > 0.0

    def columns(self, runs) -> SensorNoise:
        """The seeds of the runs ``runs``.

        Parameters
        ----------
        runs : slice or ndarray of int
            Runs to take.
        """
        return SensorNoise(self.sigma_K, self.resolution_K, self.seeds[runs])


class Thermocouples:
    """The readings of a batch through its :class:`SensorFaults`, step by step.

    Call :meth:`read` at every communication step ``k`` in order (the stuck readings
    freeze at their onset step).

    Parameters
    ----------
    faults : SensorFaults
    dt_s : float
        Communication step [s] (a drift grows by ``drift_K_per_s * dt_s`` per step).
    noise : SensorNoise, optional
        The transmitters' noise and quantisation (default: none).
    """

    def __init__(self, faults: SensorFaults, dt_s: float, noise: SensorNoise | None = None):
        self.faults = faults
        self.dt_s = dt_s
        # the seeds broadcast over the runs (one seed, or one per run)
        self.noise = None if noise is None or not noise.on else noise
        self._channels = np.arange(faults.mode.shape[0])[:, None]
        self.frozen_K = np.zeros(faults.mode.shape)
        self._stuck = faults.mode == TC_STUCK

    def read(self, true_K: np.ndarray, k: int) -> np.ndarray:
        """The readings at step ``k`` of the temperatures ``true_K`` [K].

        Parameters
        ----------
        true_K : ndarray, shape (4 n, n_runs) or (6 n, n_runs)
            The zone temperatures, then the blankets' (and with duplex thermocouples the
            zones' again, for their second elements) [K] (:meth:`read_all`).
        k : int
            Communication step.
        """
        f = self.faults
        freezing = self._stuck & (f.onset_step == k)
        draw = (None if self.noise is None
                else rules.noise_normal(self.noise.seeds[None, :], k, self._channels))
        if freezing.any():  # the healthy reading of the onset step
            self.frozen_K = np.where(freezing, self._transmitted(true_K, 0, -1.0, draw),
                                     self.frozen_K)
        elapsed = (k - f.onset_step) * self.dt_s
        signal = rules.thermocouple_reading(true_K, f.mode, elapsed, self.frozen_K, f.bias_K,
                                            f.drift_K_per_s, TC_OPEN_READING_K)
        return self._transmitted(signal, f.mode, elapsed, draw)

    def _transmitted(self, signal_K, mode, elapsed_s, draw):
        if self.noise is None:
            return signal_K
        return rules.transmitted(signal_K, mode, elapsed_s, draw, self.noise.sigma_K,
                                 self.noise.resolution_K)

    def read_all(self, zone_K: np.ndarray, blanket_K: np.ndarray, k: int):
        """``(zone readings, blanket readings, second elements' readings)`` at step ``k``
        [K], each ``(2 n, n_runs)``; the third None without duplex thermocouples (whose
        two elements read the zone's one temperature, each through its own faults and
        transmitter).

        Parameters
        ----------
        zone_K, blanket_K : ndarray, shape (2 n, n_runs)
            The zone and blanket temperatures [K].
        k : int
            Communication step.
        """
        temperatures = [zone_K, blanket_K] + ([zone_K] if self.faults.duplex else [])
        read = self.read(np.concatenate(temperatures), k)
        m = len(zone_K)
        return read[:m], read[m:2 * m], (read[2 * m:] if self.faults.duplex else None)


def for_hardware(faults: SensorFaults, duplex: bool) -> SensorFaults:
    """``faults`` as read by thermocouples with (``duplex``) or without duplex elements:
    with them, the second elements' rows added where absent (healthy).

    Parameters
    ----------
    faults : SensorFaults
    duplex : bool
        Whether the zones carry duplex thermocouples (``duplex_thermocouples``).

    Raises
    ------
    ValueError
        For a fault of a second element (``tc2_*``) without duplex thermocouples.
    """
    if faults.duplex and not duplex:
        if (faults.second_mode != TC_HEALTHY).any():
            raise ValueError("a fault of a duplex thermocouple's second element (tc2_*) "
                             "needs duplex_thermocouples (a controller parameter)")
        return SensorFaults(*(a[: 2 * faults.n_zones] for a in (
            faults.mode, faults.onset_step, faults.bias_K, faults.drift_K_per_s)))
    return faults.with_second_elements() if duplex else faults


__all__ = ["SensorFaults", "SensorNoise", "TC_OPEN_READING_K", "Thermocouples", "for_hardware"]
