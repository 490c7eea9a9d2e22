"""Thermocouple faults: what the controller and the deflection estimator read.

A sensor fault changes what is *read*, not the plant: it sits between the plant's
zone temperatures and the two components that read them (the controller's relays
and observer, and the deflection estimator). Modes, per zone and run:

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
FMU master, the in-process loop and the campaign kernel call. The onset is the first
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
#: Allowed bias [K] and drift [K/s] of an offset fault.
BIAS_RANGE_K = (-500.0, 500.0)
DRIFT_RANGE_K_PER_S = (-100.0 / 3600.0, 100.0 / 3600.0)


@dataclass(frozen=True)
class SensorFaults:
    """Thermocouple faults of a batch: one entry per zone and run.

    Parameters
    ----------
    mode : ndarray of int, shape (2 n, n_runs)
        ``TC_HEALTHY``, ``TC_OPEN``, ``TC_STUCK`` or ``TC_OFFSET``.
    onset_step : ndarray of int, shape (2 n, n_runs)
        First communication step of the fault (>= 0).
    bias_K : ndarray, shape (2 n, n_runs)
        Offset at the onset [K] (``TC_OFFSET``).
    drift_K_per_s : ndarray, shape (2 n, n_runs)
        Growth of the offset [K/s] (``TC_OFFSET``).
    """

    mode: np.ndarray
    onset_step: np.ndarray
    bias_K: np.ndarray
    drift_K_per_s: np.ndarray

    def __post_init__(self):
        shape = np.shape(self.mode)
        for name in ("mode", "onset_step", "bias_K", "drift_K_per_s"):
            value = np.asarray(getattr(self, name), int if name in ("mode", "onset_step")
                               else float)
            if value.shape != shape or value.ndim != 2:
                raise ValueError(f"{name} has shape {value.shape}: expected {shape}, "
                                 "(2 n, n_runs)")
            object.__setattr__(self, name, value)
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
    def healthy(cls, n_zones: int, n_runs: int = 1) -> SensorFaults:
        """No thermocouple fault.

        Parameters
        ----------
        n_zones : int
            Zones of both halves, ``2 n``.
        n_runs : int, default 1
        """
        zeros = np.zeros((n_zones, n_runs))
        return cls(zeros.astype(int), zeros.astype(int), zeros, zeros)

    def columns(self, runs) -> SensorFaults:
        """The faults of the runs ``runs``.

        Parameters
        ----------
        runs : slice or ndarray of int
            Columns to take.
        """
        return SensorFaults(self.mode[:, runs], self.onset_step[:, runs], self.bias_K[:, runs],
                            self.drift_K_per_s[:, runs])

    @property
    def any(self) -> bool:
        """Whether any thermocouple is faulty."""
        return bool((self.mode != TC_HEALTHY).any())


class Thermocouples:
    """The zone readings of a batch through its :class:`SensorFaults`, step by step.

    Call :meth:`read` at every communication step ``k`` in order (the stuck readings
    freeze at their onset step).

    Parameters
    ----------
    faults : SensorFaults
    dt_s : float
        Communication step [s] (a drift grows by ``drift_K_per_s * dt_s`` per step).
    """

    def __init__(self, faults: SensorFaults, dt_s: float):
        self.faults = faults
        self.dt_s = dt_s
        self.frozen_K = np.zeros(faults.mode.shape)
        self._stuck = faults.mode == TC_STUCK

    def read(self, true_K: np.ndarray, k: int) -> np.ndarray:
        """The readings at step ``k`` of the zone temperatures ``true_K`` [K].

        Parameters
        ----------
        true_K : ndarray, shape (2 n, n_runs)
            Zone temperatures [K].
        k : int
            Communication step.
        """
        f = self.faults
        freezing = self._stuck & (f.onset_step == k)
        if freezing.any():
            self.frozen_K = np.where(freezing, true_K, self.frozen_K)
        elapsed = (k - f.onset_step) * self.dt_s
        return rules.thermocouple_reading(true_K, f.mode, elapsed, self.frozen_K, f.bias_K,
                                          f.drift_K_per_s, TC_OPEN_READING_K)


__all__ = ["SensorFaults", "TC_OPEN_READING_K", "Thermocouples"]
