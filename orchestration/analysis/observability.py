"""Controllability and observability of the linear plant: Gramians, the heating zones'
authority over the mid-span deflection and the minimal viable thermocouple set.

    python -m orchestration.analysis.observability [--out docs] [--bound-K 2] [--q-K 0.01]
        [--r-K 0.5] [--sample-period-s 60] [--draws 10]

writes ``observability.md`` and the folder ``observability/`` (figures and CSVs) into
``--out`` and prints the headline numbers.

The plant is the core's linear thermal network for the nominal plant
(:func:`turbineshell.core.thermal.continuous_system`), its 45 temperature states (the two
energy accumulators dropped: they are integrators, not part of the thermal dynamics),
the 20 heaters as inputs (one column each, 0/1, rated power included), and two outputs:
the mid-span deflection ``y = c x`` (the mid-span row of the deflection model's node map
on the upper-minus-lower shell node temperatures) and the 20 zone thermocouples.

1. **Gramians** (python-control with slycot when installed, else scipy's Lyapunov
   solvers): the controllability Gramian of each heater, the output energy
   ``c W_c c^T`` of each heater on the mid-span deflection (its squared H2 norm), the
   Hankel singular values of the heater-to-mid-span system, the observability Gramian
   of the thermocouples and of sensor subsets.
2. **Zone authority** over the mid-span deflection: the steady-state gain
   ``-c A^-1 b_z`` of each heater, the deflection after one and ten hours with the
   heater on, the H2 norm; the ranking; and what a layout with fewer stations would
   keep (a station dropped, two adjacent stations sharing one relay).
3. **Minimal viable sensor set**: the observer of :mod:`turbineshell.core.observer`
   with a subset ``S`` of the thermocouples (:func:`~turbineshell.core.observer.kalman_gain`,
   same ``q``, ``r`` and sample period) has the steady prior covariance ``P_S``; its
   *worst steady error* is the largest zone-temperature standard deviation,
   ``sqrt(max diag C P_S C^T)`` over all 20 zones [K]. Greedy backward elimination
   (drop the sensor whose loss raises the worst error least, while within the bound),
   a one-for-one swap check of the final set, and an exhaustive search one size smaller
   when that is affordable. The same elimination is repeated with a second criterion that
   does not rest on the white-noise model: the worst zone-temperature error of the
   nominal observer over a 300 h cooldown on plants drawn with the campaign's component
   variability (:func:`turbineshell.scenarios.variability`), the heater sequence of the
   nominal robust-controller cooldown replayed on each.
4. **Single sensor loss**: the worst error with each thermocouple dropped from the full
   set (the analytical redundancy the thermocouple check relies on).

Exit status 0, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

# The study's matrices are 45 x 45: BLAS threads only add contention (a DARE takes ~8 ms
# on one thread, up to 20x longer with threads on a loaded machine). Effective when this
# module is the command (numpy not yet imported); an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import matplotlib  # noqa: E402
import numpy as np  # noqa: E402
from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from turbineshell.core import DeflectionModel, PlantConditions, StateLayout, preset  # noqa: E402
from turbineshell.core.observer import kalman_gain, nominal_model  # noqa: E402
from turbineshell.core.thermal import ThermalModel, continuous_system, discretise  # noqa: E402

try:  # python-control (and slycot, for its Gramians) are optional: scipy is the fallback
    import control  # noqa: E402
except ImportError:  # pragma: no cover - depends on the environment
    control = None
try:
    import slycot  # noqa: E402, F401
    HAVE_SLYCOT = True
except ImportError:  # pragma: no cover - depends on the environment
    HAVE_SLYCOT = False

EXIT_OK, EXIT_USAGE = 0, 2
#: The controller observer's design values: process noise per sample [K], thermocouple
#: noise [K], sample period [s] (turbineshell.core.observer).
Q_K, R_K, SAMPLE_PERIOD_S = 0.01, 0.5, 60.0
#: Default bound on the worst zone-temperature estimation error [K].
BOUND_K = 2.0
#: Cooldown of the variability criterion: duration and step [s]; draws; the seed.
DURATION_S, DT_S = 300 * 3600.0, 60.0
DRAWS = 10
SEED = 20260415
#: Process-noise values of the sweep of the minimal set [K per sample].
Q_SWEEP_K = (0.01, 0.03, 0.1, 0.3, 1.0)
#: Hankel singular values below this fraction of the largest are counted as negligible.
HSV_TOLERANCE = 1e-3
#: Exhaustive search one size below the greedy set when it has at most this many subsets.
EXHAUSTIVE_MAX = 2500
FOLDER = "observability"
MD_NAME = "observability.md"


# --------------------------------------------------------------------------- the plant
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


# --------------------------------------------------------------------------- Gramians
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


# --------------------------------------------------------------------------- observer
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


def covariance_criterion(plant: LinearPlant, q_K: float, r_K: float):
    """``f(subsets) -> (worst zone sigma [K], mid-span sigma [m])`` arrays, one per subset
    (0-based zone indices)."""
    def evaluate(subsets):
        out = [covariance_errors(plant, prior_covariance(plant.phi, plant.zone_nodes[list(s)],
                                                         q_K, r_K)) for s in subsets]
        return np.array(out).reshape(-1, 2).T
    return evaluate


def replayed_heaters(params, profile, duration_s: float = DURATION_S,
                     dt_s: float = DT_S) -> np.ndarray:
    """Heater states (0/1) of the nominal robust-controller cooldown, shape
    ``(n_steps, 2 n)``: the input sequence replayed on the variability draws."""
    from turbineshell.core.closed_loop import simulate
    from turbineshell.core.controller import controller_preset

    _, traj = simulate(params, profile, controller_preset("robust", params), PlantConditions(
        n_zones=params.n_zones), duration_s=duration_s, dt_s=dt_s, record_every=1)
    return traj.heater_on[:-1, :, 0].astype(float)


def model_mismatch(params, plant: LinearPlant, heaters: np.ndarray, draws: int,
                   seed: int = SEED, dt_s: float = DT_S) -> np.ndarray:
    """The nominal observer's one-step model error on each variability draw (``plant.phi``
    must be over ``dt_s``),
    ``w_k = (Phi_d - Phi) x_k + (Gamma_d - Gamma) [u_k; 1]`` [K], shape
    ``(n_steps, nT, draws)``, ``x_k`` the draw's true trajectory from the hot shutdown.

    With exact thermocouples the prior error then obeys
    ``e_{k+1} = Phi (I - L_S C_S) e_k + w_k``, ``e_0 = 0`` (the observer starts from the
    true initial state): the error of every sensor set follows from ``w`` alone.
    """
    from turbineshell.scenarios import variability

    nT, nz = plant.n_states, plant.n_zones
    v = np.concatenate([heaters, np.ones((len(heaters), 1))], axis=1).T  # (nz + 1, steps)
    gamma_nominal = plant.gamma
    w = np.empty((len(heaters), nT, draws))
    for d in range(draws):
        A, B = continuous_system(params, variability(seed, d + 1, nz))
        phi_d, gamma_d = discretise(A[:nT, :nT], B[:nT], dt_s)
        x = np.empty((len(heaters) + 1, nT))
        x[0] = plant.initial
        forced = gamma_d @ v
        for k in range(len(heaters)):
            x[k + 1] = phi_d @ x[k] + forced[:, k]
        w[:, :, d] = (x[:-1] @ (phi_d - plant.phi).T + ((gamma_d - gamma_nominal) @ v).T)
    return w


def mismatch_criterion(plant: LinearPlant, w: np.ndarray, q_K: float, r_K: float):
    """``f(subsets) -> (worst |zone error| [K], worst |mid-span error| [m])`` of the
    nominal observer with each sensor subset over the replayed cooldowns (the maxima over
    time, zones and draws of the posterior error)."""
    nT = plant.n_states

    def evaluate(subsets):
        k = len(subsets)
        M = np.empty((k, nT, nT))   # posterior-to-posterior: e+ = (I - L C)(Phi e + w)
        for i, s in enumerate(subsets):
            if len(s):
                L, _ = kalman_gain(plant.phi, plant.zone_nodes[list(s)], q_K, r_K)
                M[i] = np.eye(nT) - L @ plant.sensor_matrix(s)
            else:
                M[i] = np.eye(nT)
        MP = M @ plant.phi
        e = np.zeros((k, nT, w.shape[2]))
        worst_zone = np.zeros(k)
        worst_mid = np.zeros(k)
        for step in range(w.shape[0]):
            e = MP @ e + M @ w[step]
            worst_zone = np.maximum(worst_zone, np.abs(e[:, plant.zone_nodes]).max(axis=(1, 2)))
            worst_mid = np.maximum(worst_mid, np.abs(plant.c_mid @ e).max(axis=1))
        return np.stack([worst_zone, worst_mid])
    return evaluate


# --------------------------------------------------------------------------- sensor sets
@dataclass
class Elimination:
    """Greedy backward elimination of the thermocouples.

    Attributes
    ----------
    path : list of tuple of int
        The set after each removal, full set first, down to the empty set (0-based zones).
    worst : ndarray
        Worst zone error of each set on the path [K].
    midspan : ndarray
        Mid-span deflection error of each set on the path [m].
    first_drop : ndarray, shape (n,)
        Worst zone error with each single sensor dropped from the full set [K].
    first_drop_mid : ndarray, shape (n,)
        The same for the mid-span deflection error [m].
    bound_K : float
    evaluations : int
        Sensor sets evaluated.
    """

    path: list
    worst: np.ndarray
    midspan: np.ndarray
    first_drop: np.ndarray
    first_drop_mid: np.ndarray
    bound_K: float
    evaluations: int

    @property
    def minimal_index(self) -> int | None:
        """Index on the path of the smallest set within the bound (None if even the
        full set is not)."""
        ok = np.flatnonzero(self.worst <= self.bound_K)
        if ok.size == 0 or ok[0] != 0:
            return None
        breaks = np.flatnonzero(self.worst > self.bound_K)
        return int(breaks[0] - 1) if breaks.size else len(self.path) - 1

    @property
    def minimal(self) -> tuple | None:
        """The greedy minimal viable set (0-based zones), None if none."""
        i = self.minimal_index
        return None if i is None else self.path[i]


def backward_elimination(evaluate, n: int, bound_K: float) -> Elimination:
    """Drop, one at a time, the sensor whose removal raises the worst error least, down
    to no sensor (the path goes on past the bound so that the figure shows it).

    Parameters
    ----------
    evaluate : callable
        ``evaluate(list of subsets) -> (worst [K], mid-span [m])`` arrays.
    n : int
        Number of sensors.
    bound_K : float
    """
    current = tuple(range(n))
    worst0, mid0 = evaluate([current])
    path, worst, mid = [current], [worst0[0]], [mid0[0]]
    first = first_mid = None
    evaluations = 1
    while current:
        candidates = [tuple(s for s in current if s != drop) for drop in current]
        w, m = evaluate(candidates)
        evaluations += len(candidates)
        if first is None:
            first, first_mid = w.copy(), m.copy()
        best = int(np.argmin(w))
        current = candidates[best]
        path.append(current)
        worst.append(w[best])
        mid.append(m[best])
    return Elimination(path, np.array(worst), np.array(mid), first, first_mid, bound_K,
                       evaluations)


def swap_check(evaluate, kept: tuple, n: int) -> tuple[float, tuple | None, int]:
    """Best one-for-one swap of a kept sensor for a dropped one.

    Returns ``(best worst error [K], its set or None if no swap exists, evaluations)``.
    """
    dropped = [s for s in range(n) if s not in kept]
    swaps = [tuple(sorted(set(kept) - {a} | {b})) for a in kept for b in dropped]
    if not swaps:
        return float("nan"), None, 0
    w, _ = evaluate(swaps)
    best = int(np.argmin(w))
    return float(w[best]), swaps[best], len(swaps)


def exhaustive_best(evaluate, n: int, size: int, chunk: int = 200):
    """The subset of ``size`` sensors with the smallest worst error, over all of them.

    Returns ``(worst error [K], set, evaluations)``.
    """
    best_w, best_s, count = np.inf, None, 0
    combos = itertools.combinations(range(n), size)
    while True:
        block = list(itertools.islice(combos, chunk))
        if not block:
            break
        w, _ = evaluate(block)
        count += len(block)
        i = int(np.argmin(w))
        if w[i] < best_w:
            best_w, best_s = float(w[i]), block[i]
    return best_w, best_s, count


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


# --------------------------------------------------------------------------- zones
def zone_authority(plant: LinearPlant) -> dict:
    """Authority of each heater over the mid-span deflection.

    Returns
    -------
    dict of ndarray, shape (2 n,)
        ``dc_m`` steady-state deflection with the heater on [m]; ``step_1h_m`` and
        ``step_10h_m`` after 1 h and 10 h on from rest [m]; ``h2_m_rs`` the H2 norm
        ``sqrt(c W_c,z c^T)`` [m s^0.5]; ``dc_m_per_W`` steady gain per watt [m/W].
    """
    A, B, c = plant.A, plant.B, plant.c_mid
    dc = dc_gain(A, B, c)[0]
    h2 = np.array([np.sqrt(max(c @ gramian(A, B[:, [z]], "c") @ c, 0.0))
                   for z in range(plant.n_zones)])
    return dict(dc_m=dc, step_1h_m=step_response_at(A, B, c, 3600.0)[0],
                step_10h_m=step_response_at(A, B, c, 36000.0)[0], h2_m_rs=h2,
                dc_m_per_W=dc / plant.heater_power_W)


def layout_study(plant: LinearPlant, target_m: np.ndarray) -> list[dict]:
    """What a layout with fewer relays keeps, at steady state.

    Layouts: all ten stations; each station dropped (both its zones removed); the two end
    stations dropped; each pair of adjacent stations merged (one relay per half drives
    both blankets, same power); and 5, 4, 3, 2, 1 relays per half over contiguous groups
    of stations. For each: the mid-span authority kept (upward: the upper heaters' steady
    gains, downward: the lower ones'), the rank of the steady map from the differential
    actuations (``+1`` upper, ``-1`` lower at a group) to the deflections at the 10
    stations and mid-span, and the least-squares cancellation of ``target_m`` (those
    deflections; unconstrained, linear, steady state): its relative residual and the
    largest differential duty it needs.

    Returns
    -------
    list of dict
        ``layout``, ``relays`` per half [-], ``up_kept``, ``down_kept`` [-], ``rank`` [-],
        ``fit_residual`` [-] (residual norm over target norm), ``duty`` [-].
    """
    n = plant.n_zones // 2
    G = dc_gain(plant.A, plant.B, plant.c_stations)          # (n + 1, 2 n) [m]
    diff = G[:, :n] - G[:, n:]                                # station j: upper +1, lower -1
    up_total, down_total = G[-1, :n].sum(), -G[-1, n:].sum()
    tol = 1e-9 * np.linalg.norm(diff, 2)

    def row(name, groups):
        Mx = np.zeros((n, len(groups)))
        for k, g in enumerate(groups):
            Mx[list(g), k] = 1.0
        act = diff @ Mx
        coef, *_ = np.linalg.lstsq(act, target_m, rcond=None)
        used = sorted(set(itertools.chain(*groups)))
        return dict(layout=name, relays=len(groups),
                    up_kept=float(G[-1, used].sum() / up_total),
                    down_kept=float(-G[-1, [n + j for j in used]].sum() / down_total),
                    rank=int(np.linalg.matrix_rank(act, tol)),
                    fit_residual=float(np.linalg.norm(act @ coef - target_m)
                                       / np.linalg.norm(target_m)),
                    duty=float(np.abs(coef).max()))

    rows = [row("all 10 stations", [[j] for j in range(n)])]
    rows += [row(f"drop station {j + 1} (zones {j + 1}, {j + 1 + n})",
                 [[i] for i in range(n) if i != j]) for j in range(n)]
    rows.append(row(f"drop stations 1 and {n}", [[i] for i in range(1, n - 1)]))
    rows += [row(f"merge stations {j + 1}+{j + 2}",
                 [[i] for i in range(j)] + [[j, j + 1]] + [[i] for i in range(j + 2, n)])
             for j in range(n - 1)]
    for k in (5, 4, 3, 2, 1):
        groups = [list(g) for g in np.array_split(np.arange(n), k)]
        label = ", ".join(f"{g[0] + 1}-{g[-1] + 1}" if len(g) > 1 else f"{g[0] + 1}"
                          for g in groups)
        rows.append(row(f"{k} relays per half (stations {label})", groups))
    return rows


def uncontrolled_peak_profile(params, profile) -> tuple[np.ndarray, float]:
    """Station deflections [m] of the nominal uncontrolled cooldown at the time of its
    largest |mid-span| deflection, and that time [s]."""
    from turbineshell.core.closed_loop import simulate
    from turbineshell.core.controller import MODE_OFF, ControllerParameters

    _, traj = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                       duration_s=DURATION_S, dt_s=DT_S, record_every=10)
    mid = traj.deflection_m[:, -1, 0]
    i = int(np.argmax(np.abs(mid)))
    return traj.deflection_m[i, :, 0], float(traj.time_s[i])


# --------------------------------------------------------------------------- the study
def zone_label(z: int, n: int = 10) -> str:
    """``"7 (upper, station 7)"`` for a 0-based zone index."""
    half, station = ("upper", z + 1) if z < n else ("lower", z + 1 - n)
    return f"{z + 1} ({half}, station {station})"


def zones_1(s) -> str:
    """A 0-based sensor set as 1-based zone numbers, ``"{1, 5, 17}"``."""
    return "{" + ", ".join(str(z + 1) for z in sorted(s)) + "}" if len(s) else "{} (none)"


def run_study(q_K: float = Q_K, r_K: float = R_K, sample_period_s: float = SAMPLE_PERIOD_S,
              bound_K: float = BOUND_K, draws: int = DRAWS, log=print) -> dict:
    """Every computation of the page; returns the numbers (see :func:`write`)."""
    t_start = time.perf_counter()
    params, profile = preset()
    plant = linear_plant(params, profile, sample_period_s)
    n = plant.n_zones
    out: dict = dict(q_K=q_K, r_K=r_K, T=sample_period_s, bound_K=bound_K, draws=draws)
    eig = np.linalg.eigvals(plant.A)
    out["eig_max_imag"] = float(np.abs(eig.imag).max())
    out["tau_h"] = np.sort(-1.0 / eig.real)[::-1] / 3600.0
    out["gram_method"] = ("python-control " + control.__version__ + " with slycot"
                          if control is not None and HAVE_SLYCOT else "scipy")

    # Gramians and Hankel singular values
    Wc = gramian(plant.A, plant.B, "c")
    C_all = plant.sensor_matrix()
    Wo = gramian(plant.A, C_all, "o")
    out["res_c"] = lyapunov_residual(plant.A, plant.B, Wc, "c")
    out["res_o"] = lyapunov_residual(plant.A, C_all, Wo, "o")
    out["Wc_eig"] = np.linalg.eigvalsh(Wc)[::-1]
    out["Wo_eig"] = np.linalg.eigvalsh(Wo)[::-1]
    out["Wo_diag"] = np.diag(Wo)
    _, vectors = np.linalg.eigh(Wo)
    lay = StateLayout(params.n_zones_per_half)
    out["Wo_weakest_blanket_share"] = float((vectors[lay.blankets, 0] ** 2).sum())
    out["Wo_strongest_rotor_share"] = float(vectors[lay.rotor, -1] ** 2)
    hsv = hankel_singular_values(plant.A, plant.B, plant.c_mid[None])
    out["hsv_m"] = hsv
    out["hsv_order"] = int(np.sum(hsv > HSV_TOLERANCE * hsv[0]))
    out["tail_bound"] = {r: float(2 * hsv[r:].sum()) for r in range(1, 9)}
    if control is not None:
        sys_mid = control.ss(plant.A, plant.B, plant.c_mid[None], np.zeros((1, n)))
        out["hsv_control_m"] = None
        if HAVE_SLYCOT:
            hc = np.asarray(control.hsvd(sys_mid))
            out["hsv_control_m"] = hc
            out["hsv_control_diff"] = float(np.max(np.abs(hc[:8] - hsv[:8]) / hsv[:8]))
            complex_at = np.flatnonzero(np.abs(np.imag(hc)) > 0)
            out["hsv_control_complex"] = int(complex_at[0]) + 1 if complex_at.size else 0
        dc_full = dc_gain(plant.A, plant.B, plant.c_mid)[0]
        out["balred"] = {}
        if HAVE_SLYCOT:
            for r in (1, 2, 3, 4, 5, 6):
                red = control.balred(sys_mid, r, method="truncate")
                dc_r = np.asarray(red.dcgain()).ravel()
                out["balred"][r] = float(np.abs(dc_r - dc_full).max() / np.abs(dc_full).max())
    log(f"Gramians ({out['gram_method']}): Lyapunov residuals {out['res_c']:.1e}, "
        f"{out['res_o']:.1e}; Hankel singular values [mm] "
        + ", ".join(f"{h * 1e3:.3g}" for h in hsv[:6]))

    # zone authority and layouts
    auth = zone_authority(plant)
    out["authority"] = auth
    target, t_peak = uncontrolled_peak_profile(params, profile)
    out["peak_profile_m"], out["peak_time_h"] = target, t_peak / 3600.0
    out["layouts"] = layout_study(plant, -target)
    order = np.argsort(-np.abs(auth["dc_m"]))
    out["ranking"] = order
    out["h2_spearman"] = float(spearmanr(np.abs(auth["dc_m"]), auth["h2_m_rs"])[0])
    log("zone ranking by |steady mid-span gain| [mm]: " + ", ".join(
        f"{z + 1}: {auth['dc_m'][z] * 1e3:+.2f}" for z in order))

    # sensor sets, covariance criterion
    t0 = time.perf_counter()
    prior_covariance(plant.phi, plant.zone_nodes, q_K, r_K)
    out["dare_ms"] = 1e3 * (time.perf_counter() - t0)
    cov = covariance_criterion(plant, q_K, r_K)
    t0 = time.perf_counter()
    elim = backward_elimination(cov, n, bound_K)
    out["cov_time_s"] = time.perf_counter() - t0
    out["cov"] = elim
    out["cov_checks"] = sensor_checks(cov, elim, n, log)
    out["obs_path"] = [observability_measures(plant, s) for s in elim.path]
    log(f"covariance criterion: full set {elim.worst[0]:.3f} K, minimal set "
        f"{zones_1(elim.minimal) if elim.minimal is not None else 'none'}")
    sweep = []
    for q in sorted(set(Q_SWEEP_K) | {q_K}):
        crit = covariance_criterion(plant, q, r_K)
        e = elim if q == q_K else backward_elimination(crit, n, bound_K)
        checks = out["cov_checks"] if q == q_K else sensor_checks(crit, e, n, log)
        sweep.append(dict(q_K=q, full=e.worst[0], none=e.worst[-1],
                          first_drop_min=e.first_drop.min(), greedy=e.minimal, checks=checks,
                          minimal=checks.get("minimal"),
                          minimal_worst=checks.get("minimal_worst", float("nan"))))
        log(f"  q = {q:g} K: minimal set "
            f"{zones_1(checks['minimal']) if checks else 'none'}")
    out["q_sweep"] = sweep

    # sensor sets, variability criterion
    if draws and not np.isclose(sample_period_s, DT_S):
        log(f"variability criterion skipped: it replays the controller's {DT_S:g} s steps")
        draws = out["draws"] = 0
    if draws:
        t0 = time.perf_counter()
        heaters = replayed_heaters(params, profile, dt_s=sample_period_s)
        w = model_mismatch(params, plant, heaters, draws, dt_s=sample_period_s)
        mis = mismatch_criterion(plant, w, q_K, r_K)
        elim_m = backward_elimination(mis, n, bound_K)
        out["mis"] = elim_m
        out["mis_checks"] = sensor_checks(mis, elim_m, n, log, exhaustive=False)
        out["mis_time_s"] = time.perf_counter() - t0
        out["duty"] = float(heaters.mean())
        out["zone_duty"] = heaters.mean(axis=0)
        log(f"variability criterion: full set {elim_m.worst[0]:.2f} K, minimal set "
            f"{zones_1(elim_m.minimal) if elim_m.minimal is not None else 'none'} "
            f"({out['mis_time_s']:.0f} s)")
    out["wall_s"] = time.perf_counter() - t_start
    out["plant"] = plant
    return out


def sensor_checks(evaluate, elim: Elimination, n: int, log=print, exhaustive: bool = True
                  ) -> dict:
    """Checks of the greedy minimal set, and the minimal set they lead to.

    1. whether dropping any one more sensor from the greedy set breaks the bound (it
       does, by construction of the greedy stop);
    2. where affordable (at most :data:`EXHAUSTIVE_MAX` subsets), every set of one sensor
       fewer: if one meets the bound, it becomes the minimal set and the search goes one
       size down again;
    3. the best one-for-one swap of a kept sensor for a dropped one, on the final set.

    Returns
    -------
    dict
        ``minimal`` (0-based zones), ``minimal_worst`` [K], ``method`` ("greedy" or
        "exhaustive"), ``one_more_min`` [K], ``exhaustive``: list of
        ``(size, best worst [K], best set, sets searched, seconds)``, ``swap_worst`` [K],
        ``swap_set``, ``swap_count``; empty if even the full set exceeds the bound.
    """
    s = elim.minimal
    if s is None:
        return {}
    out: dict = dict(minimal=s, minimal_worst=float(elim.worst[elim.minimal_index]),
                     method="greedy", exhaustive=[])
    if len(s):
        w, _ = evaluate([tuple(x for x in s if x != d) for d in s])
        out["one_more_min"] = float(w.min())
    size = len(s) - 1
    while exhaustive and size >= 0 and math.comb(n, size) <= EXHAUSTIVE_MAX:
        t0 = time.perf_counter()
        w, best, count = exhaustive_best(evaluate, n, size)
        out["exhaustive"].append((size, w, best, count, time.perf_counter() - t0))
        if w > elim.bound_K:
            break
        log(f"  exhaustive search: {zones_1(best)} ({size} sensors) meets the bound "
            f"({w:.3f} K): smaller than the greedy set")
        out.update(minimal=best, minimal_worst=w, method="exhaustive")
        size -= 1
    out["swap_worst"], out["swap_set"], out["swap_count"] = swap_check(
        evaluate, out["minimal"], n)
    return out


# --------------------------------------------------------------------------- output
def _bar_figure(auth: dict, path: Path, n: int = 10) -> None:
    """Steady and 10 h mid-span gain of each heater by station, upper vs lower."""
    x = np.arange(1, n + 1)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for ax, key, title in ((axes[0], "dc_m", "steady state, heater held on"),
                           (axes[1], "step_10h_m", "after 10 h on, from rest")):
        v = auth[key] * 1e3
        ax.bar(x - 0.2, v[:n], 0.4, label="upper zone (1-10)", color="tab:red")
        ax.bar(x + 0.2, v[n:], 0.4, label="lower zone (11-20)", color="tab:blue")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("station (zone number in the upper half)")
        ax.set_xticks(x)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("mid-span deflection per heater [mm]")
    axes[0].legend(fontsize=8)
    fig.suptitle("Authority of each heater over the mid-span deflection (34 kW, nominal plant)",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _path_figure(study: dict, path: Path) -> None:
    """Worst zone error along the greedy elimination paths, with the bound."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    cov = study["cov"]
    k = [len(s) for s in cov.path]
    ax.semilogy(k, cov.worst, "o-", label=f"covariance sigma (q = {study['q_K']} K, "
                f"r = {study['r_K']} K)")
    if "mis" in study:
        mis = study["mis"]
        ax.semilogy([len(s) for s in mis.path], mis.worst, "s-",
                    label=f"worst |error|, {study['draws']} variability draws, 300 h")
    ax.axhline(study["bound_K"], color="k", ls="--", lw=1, label=f"bound {study['bound_K']} K")
    ax.set_xlabel("thermocouples kept (greedy backward elimination)")
    ax.set_xticks(range(0, 21, 2))
    ax.set_ylabel("worst zone-temperature estimation error [K]")
    ax.invert_xaxis()
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _hsv_figure(hsv: np.ndarray, path: Path) -> None:
    """Hankel singular values of the heaters-to-mid-span system."""
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    h = hsv[hsv > 0]
    ax.semilogy(np.arange(1, h.size + 1), h * 1e3, "o-", ms=3)
    ax.axhline(HSV_TOLERANCE * hsv[0] * 1e3, color="k", ls="--", lw=1,
               label=f"{HSV_TOLERANCE:g} x the largest")
    ax.set_xlabel("index")
    ax.set_ylabel("Hankel singular value [mm]")
    ax.set_title("20 heaters -> mid-span deflection", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _loss_figure(study: dict, path: Path) -> None:
    """Worst zone error with each single thermocouple lost from the full set."""
    fig, ax = plt.subplots(1, 2 if "mis" in study else 1, figsize=(10, 3.6), squeeze=False)
    items = [("cov", "covariance sigma [K]")] + ([("mis", "worst |error| under variability [K]")]
                                                  if "mis" in study else [])
    for a, (key, label) in zip(ax[0], items, strict=True):
        e = study[key]
        a.bar(np.arange(1, 21), e.first_drop, color=["tab:red"] * 10 + ["tab:blue"] * 10)
        a.axhline(e.worst[0], color="k", lw=1, label="all 20")
        a.set_xticks(np.arange(1, 21))
        a.set_xlabel("thermocouple lost (zone)")
        a.set_ylabel(label)
        a.legend(fontsize=8)
        a.grid(axis="y", alpha=0.3)
    fig.suptitle("Cost of losing one thermocouple (red: upper zones, blue: lower)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _write_csv(path: Path, header, rows) -> None:
    """A CSV with a header row."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


def write(study: dict, out: Path, command: str) -> list[Path]:
    """Write the page, its figures and CSVs under ``out``; return the paths."""
    folder = out / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    auth, n = study["authority"], study["plant"].n_zones
    paths = []
    p = folder / "zone_authority.png"
    _bar_figure(auth, p)
    paths.append(p)
    p = folder / "sensor_elimination.png"
    _path_figure(study, p)
    paths.append(p)
    p = folder / "hankel_singular_values.png"
    _hsv_figure(study["hsv_m"], p)
    paths.append(p)
    p = folder / "single_sensor_loss.png"
    _loss_figure(study, p)
    paths.append(p)

    p = folder / "zones.csv"
    rank = {int(z): i + 1 for i, z in enumerate(study["ranking"])}
    _write_csv(p, ["zone", "half", "station", "rank", "dc_mm", "dc_mm_per_kW", "step_1h_mm",
                   "step_10h_mm", "h2_mm_sqrt_s", "cov_worst_K_if_lost", "mis_worst_K_if_lost",
                   "replayed_duty"],
               [[z + 1, "upper" if z < n // 2 else "lower", z % (n // 2) + 1, rank[z],
                 f"{auth['dc_m'][z] * 1e3:.5g}", f"{auth['dc_m_per_W'][z] * 1e6:.5g}",
                 f"{auth['step_1h_m'][z] * 1e3:.5g}", f"{auth['step_10h_m'][z] * 1e3:.5g}",
                 f"{auth['h2_m_rs'][z] * 1e3:.5g}", f"{study['cov'].first_drop[z]:.5g}",
                 f"{study['mis'].first_drop[z]:.5g}" if "mis" in study else "",
                 f"{study['zone_duty'][z]:.4f}" if "mis" in study else ""]
                for z in range(n)])
    paths.append(p)
    p = folder / "sensors.csv"
    rows = []
    for key in ("cov", "mis"):
        if key not in study:
            continue
        e = study[key]
        for i, s in enumerate(e.path):
            obs = study["obs_path"][i] if key == "cov" else {}
            rows.append([key, len(s), " ".join(str(z + 1) for z in s), f"{e.worst[i]:.5g}",
                         f"{e.midspan[i] * 1e3:.5g}", obs.get("rank", ""),
                         f"{obs['gram_min']:.4g}" if obs else "",
                         f"{obs['weakest_mode_gain']:.4g}" if obs else ""])
    _write_csv(p, ["criterion", "n_sensors", "zones", "worst_zone_K", "midspan_mm",
                   "obs_rank", "gramian_min_eig_s", "weakest_mode_gain"], rows)
    paths.append(p)
    p = folder / "hankel.csv"
    _write_csv(p, ["index", "hsv_mm", "relative"],
               [[i + 1, f"{h * 1e3:.6g}", f"{h / study['hsv_m'][0]:.4g}"]
                for i, h in enumerate(study["hsv_m"])])
    paths.append(p)
    p = folder / "layouts.csv"
    _write_csv(p, ["layout", "relays_per_half", "up_kept", "down_kept", "rank",
                   "fit_residual", "duty"],
               [[r["layout"], r["relays"], f"{r['up_kept']:.4f}", f"{r['down_kept']:.4f}",
                 r["rank"], f"{r['fit_residual']:.3g}", f"{r['duty']:.4g}"]
                for r in study["layouts"]])
    paths.append(p)
    p = out / MD_NAME
    p.write_text(page(study, command))
    paths.append(p)
    return paths


def page(study: dict, command: str) -> str:
    """The Markdown page of the study (every number from ``study``)."""
    a, n = study["authority"], study["plant"].n_zones
    half = n // 2
    cov, hsv = study["cov"], study["hsv_m"]
    mm = 1e3
    L = []
    add = L.append
    add("# Controllability and observability\n")
    add("The linear plant's Gramians, the heating zones' authority over the mid-span "
        "deflection, and the thermocouples the observer can do without. Regenerate with:\n")
    add(f"```bash\n{command}\n```\n")
    add(f"(wall time {study['wall_s']:.0f} s on the machine that wrote this page; "
        f"Gramians by {study['gram_method']}). Figures and CSVs: "
        f"[`docs/{FOLDER}/`]({FOLDER}/).\n")
    add("**Model and assumptions.** The nominal `d11` plant, linear "
        f"(`continuous_system`), its {study['plant'].n_states} temperature states (24 shell "
        "nodes, 20 blankets, the rotor; the two energy accumulators are integrators and are "
        "dropped). Inputs: the 20 heaters, 0/1 each, 34 kW rated (the ambient input is a "
        "constant and takes no part). Outputs: the mid-span deflection (the deflection "
        "model's mid-span row on upper minus lower shell nodes, positive upward) and the 20 "
        "zone thermocouples. The observer is the controller's "
        "(`turbineshell.core.observer.kalman_gain`): process noise "
        f"q = {study['q_K']} K per {study['T']:.0f} s sample on every temperature, "
        f"thermocouple noise r = {study['r_K']} K. Component variability enters the "
        "covariance criterion only through q; the second criterion below puts it into "
        "the plant itself.\n")
    tau = study["tau_h"]
    add(f"The spectrum of A is real (largest imaginary part {study['eig_max_imag']:.1e} 1/s) "
        f"and stable: time constants from {tau[-1] * 3600:.0f} s (blankets) to "
        f"{tau[0]:.0f} h (slowest, the whole shell and rotor towards ambient; the next are "
        f"{tau[1]:.1f} h and {tau[2]:.1f} h). Since Phi is Schur-stable, every "
        "thermocouple subset, even the empty one, is detectable, and the DARE always has "
        "its stabilising solution.\n")

    # --- 1. Gramians
    add("## 1. Gramians and Hankel singular values\n")
    add(f"Lyapunov residuals of the Gramians, relative: controllability "
        f"{study['res_c']:.1e}, observability {study['res_o']:.1e}. The controllability "
        "Gramian from the 20 heaters has eigenvalues from "
        f"{study['Wc_eig'][0]:.3g} down to {study['Wc_eig'][-1]:.3g} K² s: "
        "every state is reachable, but the spread says how unevenly. The observability "
        f"Gramian of the 20 thermocouples spans {study['Wo_eig'][0]:.3g} to "
        f"{study['Wo_eig'][-1]:.3g} s "
        f"(condition {study['Wo_eig'][0] / study['Wo_eig'][-1]:.2g}).\n")
    lay = StateLayout(half)
    diag = study["Wo_diag"]
    add("Output energy of a unit initial error in one state (diagonal of W_o) [s]: "
        f"a zone element {np.median(diag[study['plant'].zone_nodes]):.3g} (median), "
        f"the end half-cells {diag[[0, lay.nodes_per_half - 1]].mean():.3g} (upper) and "
        f"{diag[[lay.nodes_per_half, 2 * lay.nodes_per_half - 1]].mean():.3g} (lower), a "
        f"blanket {np.median(diag[lay.blankets]):.3g}, the rotor {diag[lay.rotor]:.3g}. "
        "A blanket is seen only through its element, and an initial blanket error dies "
        f"out within its {tau[-1] * 3600:.0f} s time constant, so it leaves little output "
        "energy; the slow rotor's error stays in every element for days. The weakest "
        f"direction of W_o is {100 * study['Wo_weakest_blanket_share']:.2f} % blanket "
        "states (a fast error that decays by itself); the rotor carries "
        f"{100 * study['Wo_strongest_rotor_share']:.0f} % of the strongest.\n")
    add("Hankel singular values of the system 20 heaters → mid-span deflection [mm] "
        "(square-root method on the two Gramians):\n")
    add("| index | 1 | 2 | 3 | 4 | 5 | 6 | 7 | 8 |\n|---|" + "---|" * 8)
    add("| HSV [mm] | " + " | ".join(f"{h * mm:.3g}" for h in hsv[:8]) + " |")
    add("| relative | " + " | ".join(f"{h / hsv[0]:.2g}" for h in hsv[:8]) + " |\n")
    if study.get("hsv_control_m") is not None and study["hsv_control_complex"]:
        add(f"`control.hsvd` agrees on the leading eight to {study['hsv_control_diff']:.1g} "
            f"(relative); from index {study['hsv_control_complex']} on (values below "
            f"{study['hsv_m'][study['hsv_control_complex'] - 1] / hsv[0]:.0e} of the largest) "
            "it returns complex values, rounding, which is why the page uses the "
            "square-root method.\n")
    tb = study["tail_bound"]
    add(f"**Model order that matters:** {study['hsv_order']} values are above "
        f"{HSV_TOLERANCE:g} of the largest. The balanced-truncation bound on the error of an "
        f"order-r model, 2 Σ_(i>r) σ_i, is {tb[1] * mm:.3g} mm for r = 1, {tb[2] * mm:.3g} "
        f"for r = 2, {tb[4] * mm:.3g} for r = 4 and {tb[6] * mm:.3g} for r = 6, against "
        f"steady gains of {np.abs(a['dc_m']).min() * mm:.2f}-{np.abs(a['dc_m']).max() * mm:.2f} "
        "mm per heater.")
    if study.get("balred"):
        br = study["balred"]
        add(" `control.balred` (truncation): the largest steady-gain error over the 20 "
            "heaters, relative to the largest gain, is " + ", ".join(
                f"{100 * v:.2g} % at order {r}" for r, v in br.items()) + ".")
    add(f" One state carries most of the heaters-to-mid-span map (σ2/σ1 = "
        f"{hsv[1] / hsv[0]:.3f}); a balanced model of order 4 keeps every heater's steady "
        "gain within the percentages above, so a controller or estimator for the mid-span "
        "deflection alone needs a handful of states, not 45.\n")

    # --- 2. zones
    add("## 2. Authority of each zone over the mid-span deflection\n")
    add("![steady and 10 h mid-span gain of each heater](observability/zone_authority.png)\n")
    add("Per heater held on at 34 kW, from rest (positive = upward): steady gain "
        "-c A⁻¹ b_z, after 1 h and 10 h, and the H2 norm sqrt(c W_c,z cᵀ) "
        "(`zones.csv`). Rank by |steady gain|:\n")
    add("| rank | zone | steady [mm] | [mm/kW] | 1 h [mm] | 10 h [mm] | H2 [mm s^½] |")
    add("|---|---|---|---|---|---|---|")
    for i, z in enumerate(study["ranking"]):
        add(f"| {i + 1} | {zone_label(z, half)} | {a['dc_m'][z] * mm:+.2f} | "
            f"{a['dc_m_per_W'][z] * 1e6:+.3f} | {a['step_1h_m'][z] * mm:+.3f} | "
            f"{a['step_10h_m'][z] * mm:+.2f} | {a['h2_m_rs'][z] * mm:.3g} |")
    up, lo = a["dc_m"][:half], a["dc_m"][half:]
    h2_order = np.argsort(-a["h2_m_rs"])
    same = bool(np.array_equal(h2_order, study["ranking"]))
    ratio = up.sum() / abs(study["peak_profile_m"][-1])
    add("")
    add(f"- The sign is the convention's: an upper heater bows the shell upward "
        f"(+{up.min() * mm:.2f} to +{up.max() * mm:.2f} mm), a lower one downward "
        f"({lo.max() * mm:.2f} to {lo.min() * mm:.2f} mm). The lower zones have "
        f"{100 * np.abs(lo).sum() / up.sum():.0f} % of the upper zones' total steady "
        "authority: the lower blankets lose 1.4-2.3x more heat through their insulation "
        "(the preset's `lower_loss_profile`), so less of each heater's power reaches the "
        "shell.")
    add(f"- Authority follows the beam's sensitivity: the two mid-span stations 5 and 6 "
        f"give {up[4] * mm:.2f} mm (upper), the end stations 1 and 10 "
        f"{up[0] * mm:.2f} and {up[9] * mm:.2f} mm, "
        f"{up[[4, 5]].mean() / up[[0, 9]].mean():.2f}x less per kW. The ranking by the "
        f"H2 norm is {'the same' if same else 'close'} (Spearman rank correlation with the "
        f"steady gain {study['h2_spearman']:.2f}).")
    add(f"- All upper heaters on give {up.sum() * mm:.1f} mm steady, all lower "
        f"{lo.sum() * mm:.1f} mm. The uncontrolled cooldown's largest mid-span deflection "
        f"is {study['peak_profile_m'][-1] * mm:+.3f} mm (at {study['peak_time_h']:.0f} h), "
        f"{ratio:.0f}x less than the upper heaters' steady authority"
        + (f" (the replayed nominal cooldown of section 3 runs the heaters at a mean duty of "
           f"{100 * study['duty']:.1f} %)" if "duty" in study else "") + ".\n")
    lays = study["layouts"]
    full_rank = lays[0]["rank"]
    add("**Fewer or more zones.** Steady state, linear (`layouts.csv`). *Kept*: the "
        "fraction of the upward (upper heaters) and downward (lower heaters) mid-span "
        "authority left. *Rank*: of the steady map from the relays' differential actuation "
        "(+1 upper, -1 lower over a group of stations) to the deflections at the 10 stations "
        "and mid-span. *Residual* and *duty*: the least-squares cancellation of the "
        "uncontrolled cooldown's station profile at its largest mid-span deflection, the "
        "part left and the largest differential duty it needs (steady, unconstrained).\n")
    add("| layout | relays per half | up kept | down kept | rank | residual | duty |")
    add("|---|---|---|---|---|---|---|")
    for r in lays:
        res = "0" if r["fit_residual"] < 1e-9 else f"{100 * r['fit_residual']:.2g} %"
        add(f"| {r['layout']} | {r['relays']} | {100 * r['up_kept']:.1f} % | "
            f"{100 * r['down_kept']:.1f} % | {r['rank']} | {res} | {r['duty']:.3f} |")
    drops = [r for r in lays if r["layout"].startswith("drop station ")]
    best_drop = max(drops, key=lambda r: r["up_kept"] + r["down_kept"])
    worst_drop = min(drops, key=lambda r: r["up_kept"] + r["down_kept"])
    ends = next(r for r in lays if r["layout"].startswith("drop stations 1 and"))
    coarse = [r for r in lays if "relays per half" in r["layout"]]
    first_short = next((r for r in coarse if r["rank"] < full_rank), None)
    add("")
    add(f"- **The deflection profile has {full_rank} degrees of freedom.** The deflection "
        f"model is a beam of {full_rank} elements (the paper's), so the 11 station "
        f"deflections lie in a {full_rank}-dimensional space and any {full_rank} "
        "independent relay groups per half can cancel any steady profile: the ten "
        "stations are twice what the deflection model can tell apart. "
        + (f"Below that the profile is lost: {first_short['layout']} leaves "
           f"{100 * first_short['fit_residual']:.2g} % of the hog profile."
           if first_short else ""))
    add(f"- **Dropping a station** costs least at the ends ({best_drop['layout']}: "
        f"{100 * best_drop['up_kept']:.1f} % / {100 * best_drop['down_kept']:.1f} % of the "
        f"upward / downward mid-span authority kept), most at mid-span "
        f"({worst_drop['layout']}: {100 * worst_drop['up_kept']:.1f} % / "
        f"{100 * worst_drop['down_kept']:.1f} %). Both end stations dropped keep "
        f"{100 * ends['up_kept']:.1f} % / {100 * ends['down_kept']:.1f} %, with the profile "
        f"still cancelled (rank {ends['rank']}).")
    add("- **Merging adjacent stations** onto one relay per half keeps all the steady "
        "mid-span authority (same power) and, down to "
        f"{full_rank} relays per half, all the profile authority too; what it loses is the "
        "resolution of the *temperature* profile (each merged relay heats two elements "
        "alike), the fault tolerance of more, smaller heaters (a failed or stuck heater "
        "is then twice as large), and the per-zone thermocouple redundancy of section 4.")
    add("- **More zones** cannot add profile authority under this deflection model (it "
        f"already has {lays[0]['relays']} relays per half for {full_rank} degrees of "
        "freedom); at the same power per metre they would only split the same heat finer. "
        "What raises mid-span authority is power near mid-span: a kW at stations 5-6 "
        f"is worth {up[[4, 5]].mean() / up[[0, 9]].mean():.1f}x one at the end stations "
        f"(upper half; lower {lo[[4, 5]].mean() / lo[[0, 9]].mean():.1f}x). Smaller zones "
        "would bound the harm of a single heater fault, which this steady analysis does "
        "not measure. No plant with a different number of elements was modelled here.\n")

    # --- 3. sensors
    add("## 3. Minimal viable thermocouple set\n")
    add("![worst zone error along the elimination](observability/sensor_elimination.png)\n")
    add(f"**Bound.** Worst zone-temperature error ≤ {study['bound_K']} K (`--bound-K`). "
        "Reason: the robust controller's relay band is 1 K (`ROBUST_DESIGN.hysteresis_K`), "
        "so a zone estimate off by more than 2 K moves the relay by more than two bands, and "
        "a 2 K error at a mid-span station moves the deflection estimate by several per cent "
        "of the uncontrolled peak (docs/sensors.md).\n")
    add(f"**Criterion A, covariance (the definition).** Worst steady error = "
        "sqrt(max over the 20 zones of diag(C P_S Cᵀ)), P_S the DARE prior covariance of "
        f"the observer with the thermocouples S. One DARE of 45 states takes "
        f"{study['dare_ms']:.0f} ms; the elimination down to no sensor took "
        f"{study['cov_time_s']:.1f} s ({cov.evaluations} sets).\n")
    add("| sensors kept | zones | worst zone σ [K] | mid-span σ [mm] | obs. rank | "
        "λ_min(W_o) [s] | weakest mode gain |")
    add("|---|---|---|---|---|---|---|")
    for i, s in enumerate(cov.path):
        if len(s) in (20, 19, 18, 16, 12, 10, 8, 6, 4, 3, 2, 1, 0):
            o = study["obs_path"][i]
            add(f"| {len(s)} | {zones_1(s)} | {cov.worst[i]:.3f} | {cov.midspan[i] * mm:.4f} | "
                f"{o['rank']} | {o['gram_min']:.2g} | {o['weakest_mode_gain']:.2g} |")
    add("")
    add("*obs. rank*: numerical rank of the discrete observability matrix (SVD, relative "
        "tolerance 450 eps; a tolerance-dependent number for a plant whose modes span four "
        "decades). *λ_min(W_o)*: smallest eigenvalue of the continuous observability "
        "Gramian (0: below rounding). *Weakest mode gain*: min over the unit eigenvectors "
        "v of A of |C_S v| (PBH test; 0 = a mode the set cannot see). Every set is "
        "detectable (Φ is stable), so a weakly seen mode costs accuracy, never stability "
        "of the estimate.\n")
    ms = cov.minimal
    if ms is not None and len(ms) == 0:
        add(f"**Result A: under the observer's own noise model the bound is never "
            f"reached.** With q = {study['q_K']} K and r = {study['r_K']} K, the full set's "
            f"worst σ is {cov.worst[0]:.3f} K (mid-span {cov.midspan[0] * mm:.4f} mm) and "
            "even the open-loop predictor (no thermocouple at all, P = Φ P Φᵀ + q² I) stays "
            f"at {cov.worst[-1]:.3f} K (mid-span {cov.midspan[-1] * mm:.4f} mm), below "
            f"{study['bound_K']} K: the greedy minimal set is empty. q = {study['q_K']} K "
            "per sample says the nominal model alone predicts every zone within a fraction "
            "of a kelvin; criterion B shows that under the campaign's variability it does "
            "not. Criterion A's minimal set as a function of q (r and the bound fixed):\n")
    elif ms is not None:
        ck = study["cov_checks"]
        add(f"**Result A:** the minimal set ({ck['method']}) has {len(ck['minimal'])} "
            f"thermocouples, zones {zones_1(ck['minimal'])}, worst σ "
            f"{ck['minimal_worst']:.3f} K (full set {cov.worst[0]:.3f} K). By q (r and the "
            "bound fixed):\n")
    else:
        add(f"**Result A:** even the full set exceeds the bound ({cov.worst[0]:.3f} K). "
            "By q (r and the bound fixed):\n")
    add("| q [K/sample] | all 20 [K] | best single loss [K] | none [K] | greedy set (size) | "
        "minimal set (size) | its σ [K] | one fewer, best [K] | best swap [K] |")
    add("|---|---|---|---|---|---|---|---|---|")
    for r in study["q_sweep"]:
        g, m, c = r["greedy"], r["minimal"], r["checks"]
        if m is None:
            add(f"| {r['q_K']:g} | {r['full']:.3f} | {r['first_drop_min']:.3f} | "
                f"{r['none']:.3f} | none: the full set exceeds the bound | | | | |")
            continue
        fewer = "-"
        tried = c["exhaustive"]
        if tried and tried[-1][1] > study["bound_K"]:
            fewer = f"{tried[-1][1]:.3f} (all {tried[-1][3]} sets of {tried[-1][0]})"
        elif c["method"] == "greedy" and "one_more_min" in c:
            fewer = f"{c['one_more_min']:.3f} (its single removals)"
        elif len(m):
            fewer = f"not searched ({math.comb(20, len(m) - 1)} sets)"
        better = c.get("swap_set") and c["swap_worst"] < r["minimal_worst"]
        swap = "-" if not c.get("swap_set") else (
            f"{c['swap_worst']:.3f}" + (f" {zones_1(c['swap_set'])}" if better else ""))
        add(f"| {r['q_K']:g} | {r['full']:.3f} | {r['first_drop_min']:.3f} | {r['none']:.3f} | "
            f"{zones_1(g)} ({len(g)}) | {zones_1(m)} ({len(m)}, {c['method']}) | "
            f"{r['minimal_worst']:.3f} | {fewer} | {swap} |")
    add("")
    add("*Greedy set*: where the backward elimination stopped (dropping any one more of its "
        "thermocouples breaks the bound). *Minimal set*: the greedy set, or a smaller one "
        "found by exhaustive search of the next sizes down where affordable (at most "
        f"{EXHAUSTIVE_MAX} sets of a size). *One fewer, best*: the best worst σ of any set "
        "one smaller than the minimal set (exhaustive where it was affordable, else over the "
        "minimal set's single removals); above the bound, so no smaller set meets it. "
        "*Best swap*: the best set of the minimal set's size one swap away (a kept "
        "thermocouple for a dropped one), with its zones where it beats the minimal set's "
        "σ (the minimal set is then not the most accurate of its size, only the smallest "
        "size). P(αq, αr) = α² P(q, r): the ratio q/r decides which thermocouples matter, "
        "the scale sets the σ.\n")
    if "mis" in study:
        mis, mc = study["mis"], study["mis_checks"]
        add(f"**Criterion B, variability.** The same observer (same q, r, gain), with exact "
            f"thermocouples, on {study['draws']} plants drawn with the campaign's variability "
            "(contact resistance ±50 %, blanket losses, rotor and inter-half heat transfer "
            "±25 %): the heater sequence of the nominal robust-controller cooldown (mean duty "
            f"{100 * study['duty']:.1f} %) is replayed on each for 300 h from the hot "
            "shutdown, and the error is the largest |true − estimated| zone temperature over "
            f"time, zones and draws ({study['mis_time_s']:.0f} s for the elimination).\n")
        add("| sensors kept | zones | worst zone error [K] | worst mid-span error [mm] |")
        add("|---|---|---|---|")
        for i, s in enumerate(mis.path):
            if len(s) in (20, 19, 18, 17, 16, 15, 14, 12, 10, 6, 2, 0):
                add(f"| {len(s)} | {zones_1(s)} | {mis.worst[i]:.2f} | {mis.midspan[i] * mm:.4f} |")
        add("")
        mm_set = mis.minimal
        if mm_set is None:
            add(f"**Result B:** even the full set exceeds {study['bound_K']} K "
                f"({mis.worst[0]:.2f} K).\n")
        elif len(mm_set) == n:
            add(f"**Result B: no thermocouple can be dropped.** The full set's worst error is "
                f"{mis.worst[0]:.2f} K (mid-span {mis.midspan[0] * mm:.4f} mm), and every single "
                f"loss takes it above {study['bound_K']} K (the least costly, zone "
                f"{int(np.argmin(mis.first_drop)) + 1}, to {mis.first_drop.min():.2f} K): the "
                f"minimal viable set at {study['bound_K']} K is all 20.\n")
        else:
            add(f"**Result B:** the greedy minimal set within {study['bound_K']} K has "
                f"{len(mm_set)} thermocouples, zones {zones_1(mm_set)}, worst error "
                f"{mis.worst[mis.minimal_index]:.2f} K (full set {mis.worst[0]:.2f} K); "
                f"dropped: {zones_1(sorted(set(range(n)) - set(mm_set)))}.")
            if mc.get("swap_set"):
                add(f" Best one-for-one swap: {mc['swap_worst']:.2f} K ({mc['swap_count']} "
                    "swaps).")
            if "one_more_min" in mc:
                add(f" Dropping any one more gives at least {mc['one_more_min']:.2f} K.")
            add(" (No exhaustive search: each set is a 300 h simulation.)\n")
        duty = study["zone_duty"]
        rho = float(spearmanr(duty, mis.first_drop)[0])
        add("An unmeasured zone's error under variability is the model's error in that zone. "
            "The error when a zone's thermocouple is lost and that zone's heater duty in the "
            f"replayed cooldown have a Spearman rank correlation of {rho:.2f} (`zones.csv`: "
            "`mis_worst_K_if_lost`, `replayed_duty`; duties "
            f"{100 * duty.min():.1f}-{100 * duty.max():.1f} %). The result belongs to this "
            "cooldown's heating and these draws: a fault that shifts the heating (a failed "
            "neighbour, the x6 losses) changes which zones the model predicts worst.\n")
        add(f"**The two criteria disagree by an order of magnitude** (full set "
            f"{cov.worst[0]:.3f} K σ against {mis.worst[0]:.2f} K worst; no sensor "
            f"{cov.worst[-1]:.2f} K against {mis.worst[-1]:.1f} K): the observer's q = "
            f"{study['q_K']} K per sample stands for the variability well enough for its "
            "gain, not for the accuracy of unmeasured zones. Criterion B is the one to size "
            "a sensor set on; criterion A's numbers are a lower bound.\n")

    # --- 4. single loss
    add("## 4. Cost of losing one thermocouple\n")
    add("![worst error with each thermocouple lost](observability/single_sensor_loss.png)\n")
    fd = cov.first_drop
    add(f"Criterion A: the full set's {cov.worst[0]:.3f} K becomes "
        f"{fd.min():.3f}-{fd.max():.3f} K with one thermocouple lost; the costliest is zone "
        f"{int(np.argmax(fd)) + 1} ({fd.max():.3f} K), the cheapest zone "
        f"{int(np.argmin(fd)) + 1}.")
    if "mis" in study:
        fm = study["mis"].first_drop
        order = np.argsort(-fm)
        add(f" Criterion B: {study['mis'].worst[0]:.2f} K becomes {fm.min():.2f}-{fm.max():.2f} K; "
            "costliest " + ", ".join(f"zone {z + 1} ({fm[z]:.2f} K)" for z in order[:3])
            + ", cheapest " + ", ".join(f"zone {z + 1} ({fm[z]:.2f} K)" for z in order[::-1][:3])
            + ".")
    add(" A lost thermocouple's zone is then estimated from the model and its neighbours "
        "(`zones.csv`, columns `*_if_lost`): this is the analytical redundancy the "
        "thermocouple check uses when it replaces a flagged reading by the estimate.\n")
    add("## Limits\n")
    add("- Nominal linear model throughout; criterion A represents variability only "
        "through q (white, equal on every state), criterion B through "
        f"{study['draws']} draws of one replayed heater sequence, with exact thermocouples "
        "(no noise, no offsets) and the nominal observer gain.")
    add("- The observer here is the temperature-only design (`kalman_gain` on the 45 "
        "temperatures). The robust controller's observer adds one disturbance state per "
        "zone (`observer_disturbance_K` = 0.001 K per sample), learned while a zone's "
        "thermocouple is healthy; what that buys when a thermocouple is lost is measured on "
        "the closed loop in docs/sensors.md (worst open thermocouple 43.5 % without, 24.9 % "
        "with).")
    add("- The zone ranking and the layouts are steady-state (and 1 h / 10 h) gains of the "
        "linear plant; the relays' binary action, the blanket temperature limit and the "
        "controller's gain matrix are not part of them.")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    """Command-line entry point; exit status 0, 2 on bad arguments."""
    parser = argparse.ArgumentParser(
        prog="python -m orchestration.analysis.observability",
        description="Controllability and observability of the linear plant: Gramians, "
                    "zone authority over the mid-span deflection, minimal thermocouple set.",
        epilog="exit status: 0 done, 2 bad arguments")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    parser.add_argument("--bound-K", type=float, default=BOUND_K,
                        help=f"bound on the worst zone-temperature error [K] (default {BOUND_K})")
    parser.add_argument("--q-K", type=float, default=Q_K,
                        help=f"observer process noise per sample [K] (default {Q_K})")
    parser.add_argument("--r-K", type=float, default=R_K,
                        help=f"thermocouple noise [K] (default {R_K})")
    parser.add_argument("--sample-period-s", type=float, default=SAMPLE_PERIOD_S,
                        help=f"observer sample period [s] (default {SAMPLE_PERIOD_S:g}; "
                             "must divide 300 h)")
    parser.add_argument("--draws", type=int, default=DRAWS,
                        help=f"variability draws of criterion B, 0 to skip (default {DRAWS})")
    args = parser.parse_args(argv)
    for name, value, lo, hi in (("--bound-K", args.bound_K, 1e-6, 1e3),
                                ("--q-K", args.q_K, 1e-6, 1e2), ("--r-K", args.r_K, 1e-6, 1e2),
                                ("--sample-period-s", args.sample_period_s, 1.0, 3600.0)):
        if not (lo <= value <= hi):
            parser.error(f"{name} {value} is outside {lo:g}..{hi:g}")
    if not 0 <= args.draws <= 100:
        parser.error(f"--draws {args.draws} is outside 0..100")
    if abs(DURATION_S / args.sample_period_s - round(DURATION_S / args.sample_period_s)) > 1e-9:
        parser.error(f"--sample-period-s {args.sample_period_s} does not divide 300 h")
    from orchestration.case.study import check_writable_folder

    try:
        check_writable_folder(args.out)
    except ValueError as err:
        parser.error(str(err))
    study = run_study(args.q_K, args.r_K, args.sample_period_s, args.bound_K, args.draws)
    defaults = {"--bound-K": (args.bound_K, BOUND_K), "--q-K": (args.q_K, Q_K),
                "--r-K": (args.r_K, R_K), "--sample-period-s": (args.sample_period_s,
                                                                SAMPLE_PERIOD_S),
                "--draws": (args.draws, DRAWS)}
    command = "python -m orchestration.analysis.observability" + "".join(
        f" {k} {v:g}" for k, (v, d) in defaults.items() if v != d)
    if args.out != Path("docs"):
        command += f" --out {args.out}"
    for path in write(study, args.out, command):
        print(path)
    print(f"wall time {study['wall_s']:.0f} s")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
