"""The observability study: zone authority over the mid-span deflection, the layouts with
fewer relays, and the minimal viable thermocouple set under the covariance and the
variability criteria (:func:`run_study`; the page is :mod:`.report`, the command :mod:`.cli`).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from turbineshell.core import PlantConditions, StateLayout, preset
from turbineshell.core.observer import kalman_gain
from turbineshell.core.thermal import continuous_system, discretise
from turbineshell.core.units import COOLDOWN_S

from .maths import (
    HAVE_SLYCOT,
    Q_K,
    R_K,
    SAMPLE_PERIOD_S,
    LinearPlant,
    control,
    covariance_errors,
    dc_gain,
    gramian,
    hankel_singular_values,
    linear_plant,
    lyapunov_residual,
    observability_measures,
    prior_covariance,
    step_response_at,
)

#: Default bound on the worst zone-temperature estimation error [K].
BOUND_K = 2.0
#: Cooldown of the variability criterion: duration and step [s]; draws; the seed.
DURATION_S, DT_S = COOLDOWN_S, 60.0
DRAWS = 10
SEED = 20260415
#: Process-noise values of the sweep of the minimal set [K per sample].
Q_SWEEP_K = (0.01, 0.03, 0.1, 0.3, 1.0)
#: Hankel singular values below this fraction of the largest are counted as negligible.
HSV_TOLERANCE = 1e-3
#: Exhaustive search one size below the greedy set when it has at most this many subsets.
EXHAUSTIVE_MAX = 2500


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


def zone_label(z: int, n: int = 10) -> str:
    """``"7 (upper, station 7)"`` for a 0-based zone index."""
    half, station = ("upper", z + 1) if z < n else ("lower", z + 1 - n)
    return f"{z + 1} ({half}, station {station})"


def zones_1(s) -> str:
    """A 0-based sensor set as 1-based zone numbers, ``"{1, 5, 17}"``."""
    return "{" + ", ".join(str(z + 1) for z in sorted(s)) + "}" if len(s) else "{} (none)"


def run_study(q_K: float = Q_K, r_K: float = R_K, sample_period_s: float = SAMPLE_PERIOD_S,
              bound_K: float = BOUND_K, draws: int = DRAWS, log=print) -> dict:
    """Every computation of the page; returns the numbers (see :func:`.report.write`)."""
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
