"""The linear plant of the observability study and its system theory: Gramians,
Hankel singular values, steady and step gains, and the observer's steady prior covariance
with a subset of the thermocouples (:mod:`orchestration.analysis.observability`).

Gramians use python-control with slycot when installed, else scipy's Lyapunov solvers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

from turbineshell.core import DeflectionModel, PlantConditions, StateLayout
from turbineshell.core.observer import kalman_gain, nominal_model
from turbineshell.core.thermal import ThermalModel, continuous_system, discretise

try:  # python-control (and slycot, for its Gramians) are optional: scipy is the fallback
    import control
except ImportError:  # pragma: no cover - depends on the environment
    control = None
try:
    import slycot  # noqa: F401
    HAVE_SLYCOT = True
except ImportError:  # pragma: no cover - depends on the environment
    HAVE_SLYCOT = False

#: The controller observer's design values: process noise per sample [K], thermocouple
#: noise [K], sample period [s] (turbineshell.core.observer).
Q_K, R_K, SAMPLE_PERIOD_S = 0.01, 0.5, 60.0


@dataclass(frozen=True)
class LinearPlant:
    """The nominal plant's temperature dynamics and outputs.

    Attributes
    ----------
    A : ndarray, shape (nT, nT)
        Continuous-time state matrix [1/s].
    B : ndarray, shape (nT, 2 n)
        Heater inputs, one column per zone, rated power included [K/s].
    b_ambient : ndarray, shape (nT,)
        Constant ambient input [K/s].
    c_mid : ndarray, shape (nT,)
        Mid-span deflection per state [m/K] (upper minus lower shell nodes).
    c_stations : ndarray, shape (n + 1, nT)
        Deflection at the zone stations and mid-span per state [m/K].
    zone_nodes : ndarray of int, shape (2 n,)
        State index of the element under each zone thermocouple.
    phi, gamma : ndarray
        The observer's discrete model over one sample (:func:`nominal_model`).
    initial : ndarray, shape (nT,)
        Nominal hot-shutdown temperatures [K].
    heater_power_W : float
    """

    A: np.ndarray
    B: np.ndarray
    b_ambient: np.ndarray
    c_mid: np.ndarray
    c_stations: np.ndarray
    zone_nodes: np.ndarray
    phi: np.ndarray
    gamma: np.ndarray
    initial: np.ndarray
    heater_power_W: float

    @property
    def n_states(self) -> int:
        """Temperature states."""
        return self.A.shape[0]

    @property
    def n_zones(self) -> int:
        """Heating zones (and thermocouples)."""
        return self.B.shape[1]

    def sensor_matrix(self, sensors=None) -> np.ndarray:
        """``C`` [-] picking the thermocouples ``sensors`` (0-based zone indices; all by
        default) from the state."""
        rows = self.zone_nodes if sensors is None else self.zone_nodes[list(sensors)]
        C = np.zeros((len(rows), self.n_states))
        C[np.arange(len(rows)), rows] = 1.0
        return C


def deflection_rows(params, layout: StateLayout) -> np.ndarray:
    """Station deflections per state [m/K], shape ``(n + 1, nT)``: the node map applied
    to upper minus lower shell nodes, zero on blankets and rotor."""
    node_map = DeflectionModel(params).node_map
    rows = np.zeros((node_map.shape[0], layout.n_temperatures))
    rows[:, layout.upper] = node_map
    rows[:, layout.lower] = -node_map
    return rows


def linear_plant(params, profile, sample_period_s: float = SAMPLE_PERIOD_S) -> LinearPlant:
    """The :class:`LinearPlant` of ``params`` (nominal conditions)."""
    lay = StateLayout(params.n_zones_per_half)
    nT = lay.n_temperatures
    A, B = continuous_system(params, PlantConditions(n_zones=lay.n_zones))
    rows = deflection_rows(params, lay)
    phi, gamma, zone_nodes = nominal_model(params, sample_period_s)
    initial = ThermalModel(params).initial_state(profile)[:nT, 0]
    return LinearPlant(A[:nT, :nT], B[:nT, : lay.n_zones], B[:nT, -1], rows[-1], rows,
                       np.asarray(zone_nodes), phi, gamma, initial, params.heater_power_W)


def gramian(A: np.ndarray, B: np.ndarray, kind: str = "c", method: str = "auto") -> np.ndarray:
    """Infinite-horizon Gramian of a stable continuous-time system.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        State matrix [1/s], Hurwitz.
    B : ndarray, shape (n, m) for ``kind="c"``; the output matrix ``C`` (p, n) for ``"o"``
    kind : {"c", "o"}
        Controllability ``W_c`` (``A W + W A^T + B B^T = 0``) or observability ``W_o``
        (``A^T W + W A + C^T C = 0``).
    method : {"auto", "control", "scipy"}
        python-control's ``gram`` (needs slycot), scipy's Bartels-Stewart solver, or the
        first available.

    Returns
    -------
    ndarray, shape (n, n)
        Symmetric positive semi-definite Gramian [units of B^2 s or C^2 s].
    """
    if kind not in ("c", "o"):
        raise ValueError(f"kind = {kind!r} is invalid: allowed 'c', 'o'")
    if np.max(np.linalg.eigvals(A).real) >= 0:
        raise ValueError("A is not Hurwitz: the infinite-horizon Gramian does not exist")
    use_control = method == "control" or (method == "auto" and control is not None
                                           and HAVE_SLYCOT)
    B = np.atleast_2d(B)
    if use_control:
        if kind == "c":
            sys_ = control.ss(A, B, np.zeros((1, A.shape[0])), np.zeros((1, B.shape[1])))
        else:
            sys_ = control.ss(A, np.zeros((A.shape[0], 1)), B, np.zeros((B.shape[0], 1)))
        W = np.asarray(control.gram(sys_, kind))
    elif kind == "c":
        W = solve_continuous_lyapunov(A, -B @ B.T)
    else:
        W = solve_continuous_lyapunov(A.T, -B.T @ B)
    return 0.5 * (W + W.T)


def lyapunov_residual(A: np.ndarray, B: np.ndarray, W: np.ndarray, kind: str = "c") -> float:
    """Relative residual of the Gramian's Lyapunov equation [-] (0 for an exact solve)."""
    B = np.atleast_2d(B)
    Q = B @ B.T if kind == "c" else B.T @ B
    R = A @ W + W @ A.T + Q if kind == "c" else A.T @ W + W @ A + Q
    return float(np.abs(R).max() / np.abs(Q).max())


def _psd_factor(W: np.ndarray) -> np.ndarray:
    """``F`` with ``F F^T = W`` (negative rounding eigenvalues clipped)."""
    w, V = np.linalg.eigh(0.5 * (W + W.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def hankel_singular_values(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Hankel singular values of ``(A, B, C)``, largest first [units of the gain], by the
    square-root method on the two Gramians (robust below rounding, where
    ``control.hsvd`` returns complex values)."""
    Wc, Wo = gramian(A, B, "c"), gramian(A, np.atleast_2d(C), "o")
    return np.linalg.svd(_psd_factor(Wo).T @ _psd_factor(Wc), compute_uv=False)


def dc_gain(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Steady-state gain ``-C A^-1 B`` [units of C B s]."""
    return -np.atleast_2d(C) @ np.linalg.solve(A, B)


def step_response_at(A: np.ndarray, B: np.ndarray, C: np.ndarray, t_s: float) -> np.ndarray:
    """Output at ``t_s`` [s] of a unit step on each input from zero state (exact, ZOH)."""
    _, gamma = discretise(A, B, t_s)
    return np.atleast_2d(C) @ gamma


def prior_covariance(phi: np.ndarray, rows, q_K: float, r_K: float) -> np.ndarray:
    """Steady prior error covariance [K^2] of the observer with the thermocouples at
    state indices ``rows``: :func:`kalman_gain`'s DARE, or for no sensor at all the
    open-loop predictor's Lyapunov solution ``P = Phi P Phi^T + q^2 I`` (``Phi`` is
    Schur-stable, so every sensor set is detectable)."""
    rows = np.asarray(rows, dtype=int)
    if rows.size == 0:
        return solve_discrete_lyapunov(phi, q_K**2 * np.eye(phi.shape[0]))
    return kalman_gain(phi, rows, q_K, r_K)[1]


def covariance_errors(plant: LinearPlant, P: np.ndarray) -> tuple[float, float]:
    """``(worst zone sigma [K], mid-span deflection sigma [m])`` of a covariance ``P``."""
    zone_var = np.diag(P)[plant.zone_nodes]
    return float(np.sqrt(zone_var.max())), float(np.sqrt(plant.c_mid @ P @ plant.c_mid))


def observability_measures(plant: LinearPlant, sensors) -> dict:
    """How well the sensor set sees the state: rank of the discrete observability matrix
    (numerical, SVD), the smallest eigenvalue and the condition number of the
    continuous observability Gramian, and the weakest mode's output gain.

    Returns
    -------
    dict
        ``rank`` [-], ``gram_min`` [s], ``gram_cond`` [-], ``weakest_mode_gain`` [-]
        (the smallest ``||C_S v_i||`` over the unit eigenvectors of ``A``, PBH test).
    """
    n = plant.n_states
    if len(sensors) == 0:
        return dict(rank=0, gram_min=0.0, gram_cond=np.inf, weakest_mode_gain=0.0)
    C = plant.sensor_matrix(sensors)
    blocks, M = [], C
    for _ in range(n):
        blocks.append(M)
        M = M @ plant.phi
        M = M / max(np.abs(M).max(), 1e-300)  # row-block scaling keeps the rank test sane
    s = np.linalg.svd(np.vstack(blocks), compute_uv=False)
    rank = int(np.sum(s > s[0] * n * np.finfo(float).eps * 10))
    Wo = gramian(plant.A, C, "o")
    w = np.linalg.eigvalsh(Wo)
    _, V = np.linalg.eig(plant.A)
    V = np.real(V) / np.linalg.norm(np.real(V), axis=0)
    gains = np.linalg.norm(C @ V, axis=0)
    return dict(rank=rank, gram_min=float(max(w[0], 0.0)),
                gram_cond=float(w[-1] / max(w[0], 1e-300)), weakest_mode_gain=float(gains.min()))
