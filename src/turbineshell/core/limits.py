r"""The best any controller can do with the heaters a plant has: a lower bound on the
mid-span peak-to-peak deflection of a cooldown.

The thermal network is linear (:mod:`turbineshell.core.thermal`) and so is the
deflection (:mod:`turbineshell.core.deflection`). Every controller, whatever it
measures or knows, ends up switching each heater on or off for each step, and the
plant's state after a block of ``L`` steps is exactly

.. math::  x_{K+1} = \Phi^L x_K + \sum_{i<L} \Phi^{L-1-i} \Gamma\, u_{K,i} + c_L ,

with ``u_{K,i}`` the switchable heaters over step ``i`` of block ``K`` (``c_L`` the
ambient and the relays stuck closed; failed heaters are absent). The smallest
mid-span peak-to-peak over all heater schedules therefore bounds every controller
from below. Three relaxations keep the problem a small linear programme, and each
can only lower its value, so the bound stays a bound:

* the heaters' states ``{0, 1}`` relaxed to duties in ``[0, 1]``;
* the deflection constrained at the block ends only (the peak-to-peak over fewer
  instants is smaller);
* the cooldown cut at ``window_s``: what happens later does not constrain it, and
  inputs after the window cannot act before it.

The blankets can be held below a temperature (their rating): a physical limit of
the heaters, not of a controller. Nothing else of a controller enters: no relay
band, no sample period, perfect knowledge of the plant and of the fault from
``t = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import bmat, csr_matrix, identity, kron

from .deflection import DeflectionModel
from .parameters import HotShutdownProfile, PlantConditions, ShellParameters
from .thermal import StateLayout, ThermalModel
from .validation import check_int_range, check_range

#: scipy's linear-programming methods and options, tried in turn: HiGHS' interior point
#: without presolve (ten times its dual simplex on an air gap's programme; with presolve
#: it stops short on some plants under variability), with presolve, its dual simplex.
LP_METHODS = (("highs-ipm", {"presolve": False}), ("highs-ipm", {}), ("highs-ds", {}))
#: Micrometres per metre: the programme's unit of deflection.
MICRO = 1e6


class NoSchedule(ValueError):
    """No heater schedule meets the programme's constraints (a station cap too tight)."""


@dataclass(frozen=True)
class ScheduleBound:
    """What :func:`schedule_bound` found.

    Attributes
    ----------
    bound_m : float
        The lower bound on every controller's mid-span peak-to-peak [m].
    duty : ndarray, shape (n_zones, n_steps)
        The programme's heater duties per zone and step (NaN: a heater that
        cannot be switched, failed or stuck closed) [-].
    midspan_m : ndarray, shape (n_blocks + 1,)
        The mid-span deflection at the block ends under those duties [m].
    blanket_max_K : float
        The hottest blanket at a block end under those duties [K].
    block_s : float
        Block length [s].
    relay_schedule_m : float
        The mid-span peak-to-peak over every step of the window of the duties
        realised as on/off heaters (:func:`relay_schedule`, run through the plant): what
        one schedule of real relays achieves, an upper bound of the best [m].
    """

    bound_m: float
    duty: np.ndarray
    midspan_m: np.ndarray
    blanket_max_K: float
    block_s: float
    relay_schedule_m: float


def station_rows(params: ShellParameters) -> np.ndarray:
    """The deflection at each station per kelvin of each temperature state,
    ``(n_stations, n_temperatures)`` [m/K] (positive: hog, the upper half hotter; the
    stations in :attr:`DeflectionModel.stations_m` order, the mid-span last).

    Parameters
    ----------
    params : ShellParameters
    """
    lay = StateLayout(params.n_zones_per_half)
    node_map = DeflectionModel(params).node_map
    rows = np.zeros((node_map.shape[0], lay.n_temperatures))
    rows[:, lay.upper] = node_map
    rows[:, lay.lower] -= node_map
    return rows


def midspan_row(params: ShellParameters) -> np.ndarray:
    """The mid-span deflection per kelvin of each temperature state, ``(n_temperatures,)``
    [m/K] (positive: hog, the upper half hotter).

    Parameters
    ----------
    params : ShellParameters
    """
    return station_rows(params)[-1]


def block_system(model: ThermalModel, dt_s: float, block_steps: int):
    """The exact step over a block of ``L`` steps with the heaters' states per step as
    inputs: ``(Phi_L, Gamma_L, c_L, switchable)``, on the temperature states.

    ``Gamma_L`` is ``(n_temperatures, L, n_switchable)``: the state at the block's end
    per unit of heater ``z`` on over step ``i``; ``c_L`` the block's response to the
    ambient and to the relays stuck closed; ``switchable`` the zones (0-based) that
    are neither failed nor stuck closed.

    Parameters
    ----------
    model : ThermalModel
        One run.
    dt_s : float
        Step [s].
    block_steps : int
        ``L`` [-].
    """
    nt = model.layout.n_temperatures
    phi, gam, gam0 = model.step_matrices(dt_s)
    # the accumulators feed nothing back: the temperatures alone are the state
    phi, gam, gam0 = phi[0][:nt, :nt], gam[0][:nt], gam0[0][:nt]
    failed, stuck = model.failed[:, 0], model.stuck_on[:, 0]
    switchable = np.flatnonzero(~(failed | stuck))
    # per step: the ambient and the heaters on whatever the command (relays stuck closed)
    constant = gam0 + gam @ model.effective_heaters(np.zeros(failed.size, bool))[:, 0]
    gamma_l = np.empty((nt, block_steps, switchable.size))
    power = np.eye(nt)  # Phi^(L - 1 - i), built from the last step backwards
    c_l = np.zeros(nt)
    for i in range(block_steps - 1, -1, -1):
        gamma_l[:, i] = power @ gam[:, switchable]
        c_l += power @ constant
        power = phi @ power
    return power, gamma_l, c_l, switchable


def schedule_bound(params: ShellParameters, conditions: PlantConditions,
                   profile: HotShutdownProfile | None = None, window_s: float = 100 * 3600.0,
                   dt_s: float = 60.0, block_steps: int = 20,
                   blanket_max_K: float = np.inf, station_cap_m: float = np.inf
                   ) -> ScheduleBound:
    """The lower bound on the mid-span peak-to-peak of any controller of this plant.

    Parameters
    ----------
    params : ShellParameters
        The plant.
    conditions : PlantConditions
        Its variability and faults (failed heaters and relays stuck closed from
        ``t = 0``).
    profile : HotShutdownProfile, optional
        The state after the hot shutdown (default ``HotShutdownProfile()``).
    window_s : float
        The part of the cooldown constrained [s].
    dt_s : float
        The step over which a heater's state is held [s].
    block_steps : int
        Steps between the instants at which the deflection is constrained, ``L`` [-].
    blanket_max_K : float
        The hottest a blanket may be at those instants [K] (inf: no limit).
    station_cap_m : float
        The largest |deflection| any station may take at those instants [m] (inf: no
        limit): the clearance the mid-span may not be bought with elsewhere. A cap the
        free cooldown's first instant already exceeds leaves no schedule (an error).
    """
    check_range("dt_s", dt_s, 1.0, 3600.0)
    if not station_cap_m > 0.0:  # inf allowed: no cap
        raise ValueError(f"station_cap_m = {station_cap_m!r} is outside the allowed range "
                         "(0, inf]")
    check_int_range("block_steps", block_steps, 1, 10_000)
    n_blocks = int(round(window_s / dt_s)) // block_steps
    check_int_range("window_s / (dt_s block_steps)", n_blocks, 1, 100_000)
    model = ThermalModel(params, conditions)
    lay = model.layout
    phi_l, gamma_l, c_l, switchable = block_system(model, dt_s, block_steps)
    nt, nu = phi_l.shape[0], block_steps * switchable.size
    x0_full = model.initial_state(profile or HotShutdownProfile())[:, 0]
    x0 = x0_full[:nt]
    # the free cooldown at the block ends; the programme's states are the heaters'
    # departure from it (tens of kelvin, not hundreds: a better conditioned programme)
    free = np.empty((n_blocks + 1, nt))
    free[0] = x0
    for k in range(n_blocks):
        free[k + 1] = phi_l @ free[k] + c_l
    # the deflection in micrometres: rows of the programme of one order as the temperatures
    rows = station_rows(params) * MICRO  # every station, the mid-span last
    row = rows[-1]
    y_free = free @ row
    # variables: [u_0 .. u_{B-1} (nu each), d_1 .. d_B (nt each), M, m]
    n_u, n_x = n_blocks * nu, n_blocks * nt
    eye_b = identity(n_blocks, format="csr")
    shift = csr_matrix((np.ones(n_blocks - 1), (np.arange(1, n_blocks),
                                                np.arange(n_blocks - 1))),
                       shape=(n_blocks, n_blocks))
    # d_{K+1} = Phi_L d_K + Gamma_L u_K, d_0 = 0
    a_eq_u = kron(eye_b, csr_matrix(-gamma_l.reshape(nt, nu)))
    a_eq_x = kron(eye_b, identity(nt)) - kron(shift, csr_matrix(phi_l))
    b_eq = np.zeros(n_x)
    # y_free + row d_K <= M  and  m <= y_free + row d_K
    a_ub_x = kron(eye_b, csr_matrix(row[None, :]))
    ones = csr_matrix(np.ones((n_blocks, 1)))
    none = csr_matrix((n_blocks, 1))
    a_eq = bmat([[a_eq_u, a_eq_x, csr_matrix((n_x, 2))]], format="csc")
    a_ub = bmat([[csr_matrix((n_blocks, n_u)), a_ub_x, -ones, none],
                 [csr_matrix((n_blocks, n_u)), -a_ub_x, none, ones]], format="csc")
    b_ub = np.concatenate([-y_free[1:], y_free[1:]])
    if np.isfinite(station_cap_m):  # -cap <= y_free,s + rows_s d_K <= cap, every station
        cap = station_cap_m * MICRO
        a_st = kron(eye_b, csr_matrix(rows))
        s_free = (free[1:] @ rows.T).ravel()
        zeros = csr_matrix((a_st.shape[0], n_u + 2))
        a_ub = bmat([[a_ub], [bmat([[zeros[:, :n_u], a_st, zeros[:, n_u:]]])],
                     [bmat([[zeros[:, :n_u], -a_st, zeros[:, n_u:]]])]], format="csc")
        b_ub = np.concatenate([b_ub, cap - s_free, cap + s_free])
    y0 = float(y_free[0])
    x_upper = np.full((n_blocks, nt), np.inf)
    x_upper[:, lay.blankets] = blanket_max_K - free[1:, lay.blankets]
    bounds = np.column_stack([
        np.concatenate([np.zeros(n_u), np.full(n_x, -np.inf), [y0, -np.inf]]),
        np.concatenate([np.ones(n_u), x_upper.ravel(), [np.inf, y0]])])
    c = np.zeros(n_u + n_x + 2)
    c[-2], c[-1] = 1.0, -1.0
    for method, options in LP_METHODS:
        res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds,
                      method=method, options=options)
        if res.status in (0, 2):
            break
    if res.status == 2:
        raise NoSchedule(f"no heater schedule keeps every station within station_cap_m = "
                         f"{station_cap_m:g} m and the blankets below {blanket_max_K:g} K")
    if res.status != 0:
        raise RuntimeError(f"the schedule bound's linear programme failed: {res.message}")
    u = res.x[:n_u].reshape(n_blocks, block_steps, switchable.size)
    x = res.x[n_u:n_u + n_x].reshape(n_blocks, nt) + free[1:]
    duty = np.full((lay.n_zones, n_blocks * block_steps), np.nan)
    duty[switchable] = u.reshape(n_blocks * block_steps, switchable.size).T
    on = relay_schedule(np.nan_to_num(duty))
    mid = replay(model, x0_full, on, dt_s, row / MICRO)
    # M - m >= 0 (y0 lies between them); an interior point stops within its tolerance
    return ScheduleBound(bound_m=max(float(res.fun), 0.0) / MICRO, duty=duty,
                         midspan_m=np.concatenate([[y0], x @ row]) / MICRO,
                         blanket_max_K=float(x[:, lay.blankets].max()),
                         block_s=block_steps * dt_s,
                         relay_schedule_m=float(mid.max() - mid.min()))


def relay_schedule(duty: np.ndarray) -> np.ndarray:
    """On/off heaters whose running mean follows ``duty`` (first-order sigma-delta, per
    zone): on at a step when the duty owed so far reaches half a step, ``(n_zones,
    n_steps)`` of bool.

    Parameters
    ----------
    duty : ndarray, shape (n_zones, n_steps)
        Duties in [0, 1] per step [-].
    """
    on = np.zeros(duty.shape, bool)
    owed = np.zeros(duty.shape[0])
    for k in range(duty.shape[1]):
        owed += duty[:, k]
        on[:, k] = owed >= 0.5
        owed -= on[:, k]
    return on


def replay(model: ThermalModel, x0: np.ndarray, heaters: np.ndarray, dt_s: float,
           row: np.ndarray) -> np.ndarray:
    """The mid-span deflection at every step of a heater schedule through the plant's
    exact step, ``(n_steps + 1,)`` [m] (relays stuck closed on, failed heaters off).

    Parameters
    ----------
    model : ThermalModel
        One run.
    x0 : ndarray
        The initial state (all states).
    heaters : ndarray of bool or float, shape (n_zones, n_steps)
        The commands per step.
    dt_s : float
        Step [s].
    row : ndarray
        :func:`midspan_row` [m/K].
    """
    x = x0.copy()
    nt = row.size
    out = np.empty(heaters.shape[1] + 1)
    out[0] = row @ x[:nt]
    for k in range(heaters.shape[1]):
        x = model.step(x, model.effective_heaters(heaters[:, k] > 0.5)[:, 0], dt_s)
        out[k + 1] = row @ x[:nt]
    return out
