"""Thermal model of the two-half shell, its heating blankets and the rotor.

The model (the paper's Section III-A) is a linear thermal network:

* each shell half is a 1-D finite-difference chain of ``n + 2`` nodes along
  the axis, with unheated half-cells at both ends (Neumann boundaries) and
  ``n`` heated elements, one heating zone each;
* each heated element carries one blanket: a lumped heat capacity with a
  binary heater, a contact conductance ``A_s h_c`` to its element and a loss
  conductance to ambient through the insulation;
* upper and lower nodes at the same station exchange heat; every shell node
  exchanges heat with a single lumped rotor node; the end half-cells lose
  heat to ambient directly.

Writing ``C dT/dt = -L T + g_amb T_amb + P u`` (``L`` the weighted graph
Laplacian of the network plus the ambient conductances on its diagonal) the
state-space form is ``dx/dt = A x + B [u; 1]``. Two accumulator states carry
the heat lost to ambient and the heater energy, so that the energy balance can
be checked exactly.

Between heater switchings the system is linear and time invariant, so each
communication step is integrated exactly with a zero-order hold on the heater
commands: ``x+ = Phi x + Gamma [u; 1]`` with ``Phi, Gamma`` from one matrix
exponential of the augmented matrix ``[[A, B], [0, 0]] * dt``, cached per
parameter set and step size.

State layout (``n`` zones per half, ``nn = n + 2`` nodes per half)::

    [0, nn)                upper shell nodes, turbine end first
    [nn, 2 nn)             lower shell nodes, turbine end first
    [2 nn, 2 nn + 2 n)     blankets, in zone order (upper 1..n, lower n+1..2n)
    2 nn + 2 n             rotor
    2 nn + 2 n + 1         heat lost to ambient since t = 0 [J]
    2 nn + 2 n + 2         heater energy delivered since t = 0 [J]

Arrays carry a trailing runs axis: a state is ``(n_states, n_runs)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg import expm

from . import rules
from .parameters import HotShutdownProfile, PlantConditions, ShellParameters
from .validation import check_range


@dataclass(frozen=True)
class StateLayout:
    """Index ranges of the state vector for ``n`` zones per half.

    Parameters
    ----------
    n_zones_per_half : int
        ``n`` [-].
    """

    n_zones_per_half: int

    @cached_property
    def nodes_per_half(self) -> int:
        """Shell nodes per half: the heated elements and the two unheated end half-cells."""
        return self.n_zones_per_half + 2

    @cached_property
    def n_zones(self) -> int:
        """Heated zones in both halves."""
        return 2 * self.n_zones_per_half

    @cached_property
    def upper(self) -> slice:
        """State indices of the upper half's nodes (turbine end first)."""
        return slice(0, self.nodes_per_half)

    @cached_property
    def lower(self) -> slice:
        """State indices of the lower half's nodes (turbine end first)."""
        return slice(self.nodes_per_half, 2 * self.nodes_per_half)

    @cached_property
    def shell(self) -> slice:
        """State indices of all shell nodes (upper half, then lower)."""
        return slice(0, 2 * self.nodes_per_half)

    @cached_property
    def blankets(self) -> slice:
        """State indices of the blanket temperatures, zone 1 first."""
        start = 2 * self.nodes_per_half
        return slice(start, start + self.n_zones)

    @cached_property
    def rotor(self) -> int:
        """State index of the lumped rotor temperature."""
        return 2 * self.nodes_per_half + self.n_zones

    @cached_property
    def loss_energy(self) -> int:
        """State index of the heat lost to ambient since t = 0 [J]."""
        return self.rotor + 1

    @cached_property
    def heater_energy(self) -> int:
        """State index of the heater energy delivered since t = 0 [J]."""
        return self.rotor + 2

    @cached_property
    def n_temperatures(self) -> int:
        """Number of temperature states (shell, blankets, rotor)."""
        return self.rotor + 1

    @cached_property
    def n_states(self) -> int:
        """Number of states: the temperatures and the two energy integrators."""
        return self.rotor + 3

    @cached_property
    def n_inputs(self) -> int:
        """Heater inputs (one per zone) plus the constant ambient input."""
        return self.n_zones + 1

    @cached_property
    def zone_nodes(self) -> np.ndarray:
        """State index of the shell element under each zone, in zone order."""
        n, nn = self.n_zones_per_half, self.nodes_per_half
        return np.concatenate([np.arange(1, n + 1), nn + np.arange(1, n + 1)])

    @cached_property
    def end_cells(self) -> np.ndarray:
        """State indices of the unheated end half-cells: upper node 0, upper node n + 1,
        lower node 0, lower node n + 1."""
        nn = self.nodes_per_half
        return np.array([0, nn - 1, nn, 2 * nn - 1])


def heat_capacities(p: ShellParameters) -> np.ndarray:
    """Heat capacity of every temperature node, in state order [J/K].

    Parameters
    ----------
    p : ShellParameters
    """
    lay = StateLayout(p.n_zones_per_half)
    cell = _cell_lengths(p)
    c = np.empty(lay.n_temperatures)
    c[lay.upper] = p.mass_per_length_upper_kg_per_m * p.specific_heat_J_per_kg_K * cell
    c[lay.lower] = p.mass_per_length_lower_kg_per_m * p.specific_heat_J_per_kg_K * cell
    c[lay.blankets] = p.blanket_heat_capacity_J_per_K
    c[lay.rotor] = p.rotor_heat_capacity_J_per_K
    return c


def _cell_lengths(p: ShellParameters) -> np.ndarray:
    """Axial length of each node's control volume: half-cells at the ends [m]."""
    cell = np.full(p.n_zones_per_half + 2, p.element_length_m)
    cell[[0, -1]] *= 0.5
    return cell


def conductances(
    p: ShellParameters, c: PlantConditions
) -> tuple[np.ndarray, np.ndarray]:
    """Conductance network of the plant.

    Parameters
    ----------
    p : ShellParameters
    c : PlantConditions

    Returns
    -------
    G : ndarray, shape (n_T, n_T)
        Symmetric matrix of node-to-node conductances [W/K], zero diagonal.
    g_amb : ndarray, shape (n_T,)
        Conductance of each node to ambient [W/K].
    """
    G, g_amb = conductance_networks(p, [c])
    return G[0], g_amb[0]


def conductance_networks(
    p: ShellParameters, conditions: Sequence[PlantConditions]
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`conductances` of many condition sets at once (a system per variability
    draw costs one pass of array operations, not a Python loop over the links).

    Parameters
    ----------
    p : ShellParameters
    conditions : sequence of PlantConditions

    Returns
    -------
    G : ndarray, shape (n_conditions, n_T, n_T)  [W/K]
    g_amb : ndarray, shape (n_conditions, n_T)  [W/K]
    """
    for c in conditions:
        if c.n_zones != p.n_zones:
            raise ValueError(
                f"PlantConditions.n_zones = {c.n_zones} does not match the parameters' "
                f"{p.n_zones} zones"
            )
    lay = StateLayout(p.n_zones_per_half)
    n, nn, nz = p.n_zones_per_half, lay.nodes_per_half, lay.n_zones
    cell = _cell_lengths(p)

    def factor(name):  # one value per condition set, (n_conditions, 1)
        return np.array([getattr(c, name) for c in conditions], dtype=float)[:, None]

    G = np.zeros((len(conditions), lay.n_temperatures, lay.n_temperatures))
    g_amb = np.zeros((len(conditions), lay.n_temperatures))

    def link(i, j, g):  # every pair is linked once, so G holds each g exactly
        G[:, i, j] = g
        G[:, j, i] = g

    nodes = np.arange(nn)
    axial = p.axial_conduction_W_m_per_K * factor("axial_conduction_factor") \
        / p.element_length_m
    for offset in (0, nn):
        link(offset + nodes[:-1], offset + nodes[1:], axial)
    link(nodes, nn + nodes,
         p.interhalf_conductance_W_per_m_K * factor("interhalf_htc_factor") * cell)
    g_rotor = p.rotor_conductance_W_per_m_K * factor("rotor_htc_factor") * cell
    link(nodes, lay.rotor, g_rotor)
    link(nn + nodes, lay.rotor, g_rotor)

    lower_profile = np.asarray(p.lower_loss_profile)
    loss_upper, loss_lower = factor("loss_upper_factor"), factor("loss_lower_factor")
    half_loss = np.concatenate(
        [np.broadcast_to(loss_upper, (len(conditions), n)), lower_profile * loss_lower], axis=1
    )
    blanket_nodes = np.arange(lay.blankets.start, lay.blankets.stop)
    contact = np.array([c.contact_resistance_factor for c in conditions]).reshape(-1, nz)
    ambient = np.array([c.ambient_loss_factor for c in conditions]).reshape(-1, nz)
    link(blanket_nodes, lay.zone_nodes, p.blanket_contact_conductance_W_per_K / contact)
    g_amb[:, blanket_nodes] = p.blanket_loss_upper_W_per_K * half_loss * ambient
    g_amb[:, [0, nn - 1]] = p.end_loss_W_per_K * loss_upper
    g_amb[:, [nn, 2 * nn - 1]] = p.end_loss_W_per_K * lower_profile[[0, -1]] * loss_lower
    return G, g_amb


def continuous_system(
    p: ShellParameters, c: PlantConditions
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time matrices of ``dx/dt = A x + B [u; 1]``.

    ``u`` is the effective on/off state (0 or 1) of each heater in zone order;
    the last input is the constant 1 that carries the ambient temperature.

    Parameters
    ----------
    p : ShellParameters
    c : PlantConditions

    Returns
    -------
    A : ndarray, shape (n_states, n_states)  [1/s]
    B : ndarray, shape (n_states, n_zones + 1)  [K/s] and [W] for the accumulators
    """
    A, B = continuous_systems(p, [c])
    return A[0], B[0]


def continuous_systems(
    p: ShellParameters, conditions: Sequence[PlantConditions]
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`continuous_system` of many condition sets at once: ``A`` of shape
    ``(n_conditions, n_states, n_states)`` [1/s], ``B`` of shape
    ``(n_conditions, n_states, n_zones + 1)``.

    Parameters
    ----------
    p : ShellParameters
    conditions : sequence of PlantConditions
    """
    lay = StateLayout(p.n_zones_per_half)
    G, g_amb = conductance_networks(p, conditions)
    cap = heat_capacities(p)
    nT, runs = lay.n_temperatures, len(conditions)
    A = np.zeros((runs, lay.n_states, lay.n_states))
    B = np.zeros((runs, lay.n_states, lay.n_inputs))
    diagonal = np.arange(nT)
    laplacian = G
    laplacian[:, diagonal, diagonal] = -(G.sum(axis=2) + g_amb)  # G's diagonal is zero
    A[:, :nT, :nT] = laplacian / cap[:, None]
    B[:, :nT, -1] = g_amb * p.ambient_temperature_K / cap
    blanket_rows = np.arange(lay.blankets.start, lay.blankets.stop)
    B[:, blanket_rows, np.arange(lay.n_zones)] = p.heater_power_W / cap[blanket_rows]
    # Accumulators: dE_loss/dt = sum g_amb (T - T_amb); dE_heat/dt = P sum u.
    A[:, lay.loss_energy, :nT] = g_amb
    B[:, lay.loss_energy, -1] = -g_amb.sum(axis=1) * p.ambient_temperature_K
    B[:, lay.heater_energy, : lay.n_zones] = p.heater_power_W
    return A, B


def discretise(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``dx/dt = A x + B v``.

    Works on stacked systems (leading batch axes). Returns ``Phi = e^{A dt}``
    and ``Gamma = int_0^dt e^{A s} ds B``.

    Parameters
    ----------
    A : ndarray, shape (..., n, n)
    B : ndarray, shape (..., n, m)
    dt_s : float
        Step [s].
    """
    n, m = A.shape[-1], B.shape[-1]
    aug = np.zeros(A.shape[:-2] + (n + m, n + m))
    aug[..., :n, :n] = A * dt_s
    aug[..., :n, n:] = B * dt_s
    e = expm(aug)
    return e[..., :n, :n], e[..., :n, n:]


class ThermalModel:
    """Exact-step thermal model for one or many runs.

    Parameters
    ----------
    params : ShellParameters
    conditions : PlantConditions or sequence of PlantConditions, optional
        One set shared by all runs, or one per run. Runs that share the
        matrix-relevant conditions (everything but heater faults) share one
        discretised system, so a batch of heater-fault scenarios costs one
        dense matrix product per step.
    n_runs : int, optional
        Number of runs when a single ``conditions`` is shared (default 1).
    gemm_groups : int, optional
        Up to this many distinct systems are stepped group by group with dense
        products, beyond run by run (default :attr:`GEMM_GROUPS`).
    """

    #: Up to this many distinct systems a batch steps group by group with dense
    #: matrix products; beyond, run by run with one batched product.
    GEMM_GROUPS = 64

    def __init__(
        self,
        params: ShellParameters,
        conditions: PlantConditions | Sequence[PlantConditions] | None = None,
        n_runs: int | None = None,
        gemm_groups: int | None = None,
    ):
        self.params = params
        self.gemm_groups = self.GEMM_GROUPS if gemm_groups is None else gemm_groups
        self.layout = StateLayout(params.n_zones_per_half)
        if conditions is None:
            conditions = PlantConditions(n_zones=params.n_zones)
        if isinstance(conditions, PlantConditions):
            conditions = [conditions] * (1 if n_runs is None else n_runs)
        elif n_runs is not None and n_runs != len(conditions):
            raise ValueError(
                f"n_runs = {n_runs} does not match the {len(conditions)} conditions given"
            )
        if len(conditions) == 0:
            raise ValueError("conditions is empty: at least one run is required")
        self.conditions = tuple(conditions)
        self.n_runs = len(self.conditions)
        keys: dict[tuple, int] = {}
        self.group_of_run = np.array(
            [keys.setdefault(cond.matrix_key(), len(keys)) for cond in self.conditions]
        )
        self.runs_of_group = [np.flatnonzero(self.group_of_run == g) for g in range(len(keys))]
        first_of_group = [int(runs[0]) for runs in self.runs_of_group]
        self.A, self.B = continuous_systems(params, [self.conditions[i] for i in first_of_group])
        self.failed = np.array([cond.heater_failed for cond in self.conditions]).T
        self.stuck_on = np.array([cond.heater_stuck_on for cond in self.conditions]).T
        self.heat_capacity = heat_capacities(params)
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    @property
    def n_groups(self) -> int:
        """Number of distinct discretised systems in the batch."""
        return self.A.shape[0]

    def initial_state(self, profile: HotShutdownProfile | None = None) -> np.ndarray:
        """State after a hot shutdown, shape ``(n_states, n_runs)``.

        Blankets start at the temperature of their shell element; both
        accumulators start at zero.

        Parameters
        ----------
        profile : HotShutdownProfile, optional
            Default: ``HotShutdownProfile()``.
        """
        profile = profile or HotShutdownProfile()
        lay, p = self.layout, self.params
        xi = p.node_positions_m / p.span_m
        x = np.zeros((lay.n_states, self.n_runs))
        x[lay.upper] = profile.upper(xi)[:, None]
        x[lay.lower] = profile.lower(xi)[:, None]
        x[lay.blankets] = x[lay.zone_nodes]
        x[lay.rotor] = profile.rotor_K
        return x

    def effective_heaters(self, command: np.ndarray) -> np.ndarray:
        """Heater on/off state after faults, shape ``(n_zones, n_runs)`` of 0.0/1.0.

        A stuck-on heater is on whatever its command; a failed heater is off.

        Parameters
        ----------
        command : ndarray of bool, shape (n_zones, n_runs) or (n_zones,)
            The relay commands (a 1-D command is shared by all runs).
        """
        cmd = np.asarray(command, dtype=bool)
        if cmd.ndim == 1:  # one command per zone, shared by every run
            cmd = cmd[:, None]
        if cmd.shape[0] != self.failed.shape[0]:
            raise ValueError(
                f"heater command has {cmd.shape[0]} zones: exactly {self.failed.shape[0]} required"
            )
        cmd = np.broadcast_to(cmd, self.failed.shape)
        return rules.effective_heater(cmd, ~self.failed, self.stuck_on, False).astype(float)

    def step_matrices(self, dt_s: float):
        """Cached ``(Phi, Gamma_heaters, gamma_ambient)`` for step ``dt_s`` [s].

        Parameters
        ----------
        dt_s : float
            Step [s].
        """
        hit = self._cache.get(dt_s)
        if hit is None:
            dt_s = check_range("dt_s", dt_s, 1e-6, 1e7)
            phi, gamma = discretise(self.A, self.B, dt_s)
            # dE_heat/dt = P sum(u) integrates exactly to P dt sum(u): replace the
            # matrix exponential's rounding (~1e-11 J per step, which let the
            # delivered energy drift below zero with every heater off)
            h, nz = self.layout.heater_energy, self.layout.n_zones
            phi[..., h, :] = 0.0
            phi[..., h, h] = 1.0
            gamma[..., h, :] = 0.0
            gamma[..., h, :nz] = self.B[:, h, :nz] * dt_s
            hit = (phi, gamma[..., :-1], gamma[..., -1])
            if len(self._cache) > 16:
                self._cache.clear()
            self._cache[dt_s] = hit
        return hit

    def step(self, x: np.ndarray, heater_on: np.ndarray, dt_s: float) -> np.ndarray:
        """Advance the state by one step with heater states held constant.

        Parameters
        ----------
        x : ndarray, shape (n_states, n_runs), or (n_states,) for a single run
            State at the start of the step.
        heater_on : ndarray, shape (n_zones, n_runs), or (n_zones,) with a 1-D state
            *Effective* heater states (after faults, see
            :meth:`effective_heaters`) held over the step, 0 or 1.
        dt_s : float
            Step size [s].

        Returns
        -------
        ndarray, shape (n_states, n_runs)
        """
        phi, gam, gam0 = self.step_matrices(dt_s)
        if x.ndim == 1:  # one run without the runs axis: the FMU slave's fast path
            if self.n_runs != 1:
                raise ValueError(f"a 1-D state needs n_runs = 1, this model has {self.n_runs}")
            return phi[0] @ x + (gam[0] @ heater_on + gam0[0])
        if self.n_groups == 1:
            return phi[0] @ x + gam[0] @ heater_on + gam0[0][:, None]
        if self.n_groups <= self.gemm_groups:  # a few large groups: one dense product each
            out = np.empty_like(x)
            for g, runs in enumerate(self.runs_of_group):
                out[:, runs] = phi[g] @ x[:, runs] + gam[g] @ heater_on[:, runs] \
                    + gam0[g][:, None]
            return out
        g = self.group_of_run
        out = np.einsum("rij,jr->ir", phi[g], x)
        out += np.einsum("rij,jr->ir", gam[g], heater_on)
        out += gam0[g].T
        return out

    # ----- outputs -----------------------------------------------------------
    def zone_temperatures(self, x: np.ndarray) -> np.ndarray:
        """Shell element temperature under each zone (thermocouple) [K].

        Parameters
        ----------
        x : ndarray, shape (n_states, ...)
            State.
        """
        return x[self.layout.zone_nodes]

    def stored_energy(self, x: np.ndarray) -> np.ndarray:
        """Sensible heat of all nodes relative to 0 K, per run [J].

        Parameters
        ----------
        x : ndarray, shape (n_states, ...)
            State.
        """
        return self.heat_capacity @ x[: self.layout.n_temperatures]
