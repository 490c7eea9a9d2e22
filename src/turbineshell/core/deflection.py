r"""Stringed-beam model of the vertical shell deflection (the paper's Section III-B).

The shell is a beam of span ``L``, simply supported at both ends, made of
``N`` elements joined with matched slope and deflection. Element ``e`` spans
``[a_e, b_e]`` and carries a uniform top-to-bottom differential ``dT_e``; by
Roark's thermal-bow relation its curvature is constant,

.. math:: y''(x) = -\kappa_e, \qquad \kappa_e = \gamma\,\Delta T_e / t_b ,

with ``y`` positive upward and ``dT = T_upper - T_lower``: an upper half
hotter than the lower half bows the shell upward (hogging, ``y > 0``).

Closed form (derived here; the paper prints only two elements, with typos).
Integrating twice with ``y(0) = 0`` gives
``y(x) = theta_A x - sum_e kappa_e F_e(x)`` with the ramp integrals

.. math::

    F_e(x) = \int_{a_e}^{\min(x, b_e)} (x - s)\,ds =
    \begin{cases}
      0 & x \le a_e \\
      (x - a_e)^2 / 2 & a_e < x \le b_e \\
      l_e\,(x - m_e) & x > b_e
    \end{cases}

(``l_e = b_e - a_e``, ``m_e`` the element midpoint); ``y(L) = 0`` fixes the
left-end slope ``theta_A = sum_e kappa_e F_e(L) / L = sum_e kappa_e l_e (L - m_e) / L``.
Slope and deflection are continuous at every joint by construction. The map
from the element differentials to the deflections at any stations is
therefore a constant matrix, ``y = S dT``, computed once; nothing is solved
at run time. For one element this is Roark's ``y_mid = gamma dT L^2 / (8 t_b)``.

Corrected two-element result, in the paper's notation (``x_1`` from A,
``x_2`` from C, ``y_i = theta x_i + c dT_i x_i^2 / 2``, ``c = gamma / t_b``):

.. math::

    \theta_C = -\frac{c}{2}\,\frac{\Delta T_1 l_1^2 + \Delta T_2 l_2^2
               + 2 \Delta T_2 l_1 l_2}{l_1 + l_2}, \qquad
    \theta_A = \frac{l_2}{l_1}\theta_C + \frac{c}{2 l_1}
               \left(\Delta T_2 l_2^2 - \Delta T_1 l_1^2\right).

The paper's ``theta_C`` squares the differentials and flips the sign of its
first term. (The paper's ``y`` there is positive in the direction of the
curvature ``c dT``; ours is its negative, upward for an upper half hotter.)

Element differentials come from the shell nodes: ``dT_e`` is the
volume-weighted mean of ``T_upper - T_lower`` over the finite-difference
control volumes the element overlaps (end half-cells included).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .parameters import ShellParameters
from .validation import check_int_range


def ramp_integrals(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``F_e(x) = int_{a_e}^{min(x, b_e)} (x - s) ds`` for every station and element.

    Returns shape ``(len(x), len(a))`` [m^2].

    Parameters
    ----------
    x : array_like
        Stations [m].
    a, b : ndarray
        Left and right edges of the elements [m].
    """
    x = np.asarray(x, dtype=float)[:, None]
    top = np.clip(x, a, b)
    return np.where(x > a, (x - a) * (top - a) - 0.5 * (top - a) ** 2, 0.0)


def influence_matrix(
    stations_m: np.ndarray, edges_m: np.ndarray, gamma_per_K: float, depth_m: float
) -> np.ndarray:
    """Matrix ``S`` with ``y(stations) = S @ dT_elements`` [m/K].

    Parameters
    ----------
    stations_m : array_like
        Positions where the deflection is wanted, in ``[0, L]`` [m].
    edges_m : array_like
        Element edges ``0 = e_0 < e_1 < ... < e_N = L`` [m].
    gamma_per_K : float
        Expansion coefficient [1/K].
    depth_m : float
        Beam depth t_b [m].
    """
    edges = np.asarray(edges_m, dtype=float)
    a, b = edges[:-1], edges[1:]
    span = edges[-1] - edges[0]
    stations = np.asarray(stations_m, dtype=float) - edges[0]
    a, b = a - edges[0], b - edges[0]
    theta_a = ramp_integrals(np.array([span]), a, b)[0] / span
    c = gamma_per_K / depth_m
    return c * (stations[:, None] * theta_a[None, :] - ramp_integrals(stations, a, b))


def overlap_weights(node_edges_m: np.ndarray, element_edges_m: np.ndarray) -> np.ndarray:
    """Length-weighted averaging matrix from control volumes to beam elements.

    Returns ``W`` of shape ``(N_elements, N_nodes)`` whose rows sum to one.

    Parameters
    ----------
    node_edges_m : ndarray
        Edges of the finite-difference control volumes [m].
    element_edges_m : ndarray
        Edges of the beam elements [m].
    """
    lo = np.maximum(element_edges_m[:-1, None], node_edges_m[None, :-1])
    hi = np.minimum(element_edges_m[1:, None], node_edges_m[None, 1:])
    overlap = np.clip(hi - lo, 0.0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


@lru_cache(maxsize=8)
def _end_padding_index(n: int) -> np.ndarray:
    """Zone index of each node of a half: node j takes zone j, the ends repeat 1 and n."""
    return np.r_[0, np.arange(n), n - 1]


@dataclass(frozen=True)
class BeamGeometry:
    """Stations and element layout of the deflection model.

    Parameters
    ----------
    n_elements : int
        Number of beam elements N (5 in the paper) [-].
    """

    n_elements: int = 5

    def __post_init__(self):
        check_int_range("n_elements", self.n_elements, 1, 1000)


class DeflectionModel:
    """Closed-form deflection of the shell from its node temperatures.

    Outputs are the deflections at the heated-element stations (zone
    stations ``x_j = j h``, j = 1..n) followed by mid-span ``x = L/2`` [m].

    Parameters
    ----------
    params : ShellParameters
    geometry : BeamGeometry, optional
    """

    def __init__(self, params: ShellParameters, geometry: BeamGeometry | None = None):
        self.params = params
        self.geometry = geometry or BeamGeometry()
        p, n_el = params, self.geometry.n_elements
        h = p.element_length_m
        n_nodes = p.n_zones_per_half + 2
        node_edges = np.concatenate([[0.0], (np.arange(n_nodes - 1) + 0.5) * h, [p.span_m]])
        self.element_edges_m = np.linspace(0.0, p.span_m, n_el + 1)
        self.weights = overlap_weights(node_edges, self.element_edges_m)
        self.stations_m = np.concatenate(
            [np.arange(1, p.n_zones_per_half + 1) * h, [0.5 * p.span_m]]
        )
        self.influence = influence_matrix(
            self.stations_m, self.element_edges_m, p.thermal_expansion_per_K, p.beam_depth_m
        )
        #: Direct map from node differentials to station deflections [m/K].
        self.node_map = self.influence @ self.weights

    @property
    def n_stations(self) -> int:
        """Zone stations plus mid-span."""
        return self.stations_m.size

    def element_differentials(self, t_upper: np.ndarray, t_lower: np.ndarray) -> np.ndarray:
        """Element differentials ``dT_e`` [K], shape ``(N, n_runs)``.

        Parameters
        ----------
        t_upper, t_lower : ndarray, shape (n + 2, n_runs) or (n + 2,)
            Node temperatures of each half, ends included [K].
        """
        return self.weights @ (np.asarray(t_upper) - np.asarray(t_lower))

    def deflection(self, t_upper: np.ndarray, t_lower: np.ndarray) -> np.ndarray:
        """Deflections at the zone stations and mid-span [m], positive upward.

        Parameters
        ----------
        t_upper, t_lower : ndarray, shape (n + 2, n_runs) or (n + 2,)
            Node temperatures of each half, ends included [K].
        """
        return self.node_map @ (np.asarray(t_upper) - np.asarray(t_lower))

    def zone_estimate_map(self, n_zones_per_half: int) -> np.ndarray:
        """Matrix ``E`` [m/K], ``(n, 2 n)``, from the zone thermocouples to the
        estimated deflection at the zone stations (end cells taken equal to their
        neighbours, :meth:`nodes_from_zones`): the deflection estimator's map.

        Parameters
        ----------
        n_zones_per_half : int
            Zones per half ``n`` [-].
        """
        n = n_zones_per_half
        upper, lower = self.nodes_from_zones(np.eye(2 * n), n)
        return self.node_map[:n] @ (upper - lower)

    def end_cell_map(self, n_zones_per_half: int) -> np.ndarray:
        """``M_end`` [m/K], ``(n, 2)``: deflection at the zone stations per kelvin of the
        unheated end half-cells' differentials ``T_u - T_l`` (node 0, node n + 1), the
        columns :meth:`zone_estimate_map` fills by taking each end cell equal to its
        neighbour (:meth:`nodes_from_zones`).

        Parameters
        ----------
        n_zones_per_half : int
            Zones per half ``n`` [-].
        """
        n = n_zones_per_half
        return self.node_map[:n, [0, n + 1]]

    def station_sensitivity(self, n_zones_per_half: int) -> np.ndarray:
        """``S`` [m/K], ``(n, n)``: estimated deflection at the stations per kelvin of
        outer-loop correction ``c_j`` (upper zone ``+c_j``, lower zone ``-c_j``).

        Parameters
        ----------
        n_zones_per_half : int
            Zones per half ``n`` [-].
        """
        n = n_zones_per_half
        return 2.0 * self.zone_estimate_map(n)[:, :n]

    @staticmethod
    def nodes_from_zones(
        t_zone: np.ndarray, n_zones_per_half: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Node temperatures estimated from zone thermocouples alone.

        The unheated end half-cells have no sensor; with Neumann ends the
        zero-gradient estimate is the neighbouring element's temperature.

        Parameters
        ----------
        t_zone : ndarray, shape (2 n, ...)
            Zone temperatures in zone order [K].
        n_zones_per_half : int
            Zones per half ``n`` [-].
        """
        upper = _end_padding_index(n_zones_per_half)
        t_zone = np.asarray(t_zone)
        return t_zone[upper], t_zone[upper + n_zones_per_half]
