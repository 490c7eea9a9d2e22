"""Tests of the stringed-beam deflection model against beam-theory oracles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from turbineshell.core import BeamGeometry, DeflectionModel, ShellParameters, preset
from turbineshell.core.deflection import influence_matrix, overlap_weights

P = ShellParameters()
C = P.thermal_expansion_per_K / P.beam_depth_m  # curvature per kelvin, gamma / t_b [1/(m K)]
L = P.span_m


def roark(x: np.ndarray, dT: float) -> np.ndarray:
    """Roark Table 8.1 thermal bow, simply supported: y = gamma dT x (L - x) / (2 t_b)."""
    return C * dT * x * (L - x) / 2


def halves(model: DeflectionModel, dT_nodes: np.ndarray, base: float = 650.0):
    """Upper/lower node temperatures with the given differential on a common base."""
    dT_nodes = np.asarray(dT_nodes, dtype=float)
    return base + dT_nodes, np.full_like(dT_nodes, base)


# ----- 2a: Roark uniform case ------------------------------------------------
@pytest.mark.parametrize("n_elements", [1, 2, 5, 7])
def test_uniform_differential_is_roark_parabola(n_elements):
    """Oracle: Roark's uniform bow, y_mid = gamma dT L^2/(8 t_b) and the full parabola."""
    model = DeflectionModel(P, BeamGeometry(n_elements))
    dT = 12.5
    y = model.deflection(*halves(model, np.full(P.n_zones_per_half + 2, dT)))
    assert model.stations_m[-1] == pytest.approx(L / 2)
    assert y[-1] == pytest.approx(C * dT * L**2 / 8, rel=1e-12)
    np.testing.assert_allclose(y, roark(model.stations_m, dT), rtol=1e-12)
    # the influence matrix alone, at arbitrary stations and unequal elements
    edges = np.concatenate([[0.0], np.sort(np.random.default_rng(n_elements).uniform(
        0, L, n_elements - 1)), [L]])
    xs = np.linspace(0, L, 31)
    S = influence_matrix(xs, edges, P.thermal_expansion_per_K, P.beam_depth_m)
    np.testing.assert_allclose(S @ np.full(n_elements, dT), roark(xs, dT), rtol=1e-12,
                               atol=1e-12 * C * dT * L**2)


# ----- 2b: two-element closed form (paper notation) --------------------------
def paper_thetas_corrected(dT1, dT2, l1, l2, c):
    """theta_C, theta_A solved here from the paper's two matching conditions at B.

    l1 th_A - l2 th_C = c/2 (dT2 l2^2 - dT1 l1^2) and th_A + th_C = -c (dT1 l1 + dT2 l2).
    """
    M = np.array([[l1, -l2], [1.0, 1.0]])
    rhs = np.array([c / 2 * (dT2 * l2**2 - dT1 * l1**2), -c * (dT1 * l1 + dT2 * l2)])
    th_a, th_c = np.linalg.solve(M, rhs)
    closed_c = -c / 2 * (dT1 * l1**2 + dT2 * l2**2 + 2 * dT2 * l1 * l2) / (l1 + l2)
    closed_a = l2 / l1 * closed_c + c / (2 * l1) * (dT2 * l2**2 - dT1 * l1**2)
    assert th_c == pytest.approx(closed_c, rel=1e-12)
    assert th_a == pytest.approx(closed_a, rel=1e-12)
    return closed_c, closed_a


def paper_theta_c_as_printed(dT1, dT2, l1, l2, c):
    """The paper's printed theta_C (squared differentials in the first term)."""
    num = c / (2 * l1) * (dT2**2 * l2**2 - dT1**2 * l1**2) - c * (dT1 * l1 + dT2 * l2)
    return num / (l2 / l1 + 1)


@pytest.mark.parametrize(("dT1", "dT2", "l1"), [(8.0, -3.0, 2.2), (-5.0, 11.0, 4.1),
                                                 (6.0, 6.0, 1.3)])
def test_two_element_closed_form_unequal_lengths(dT1, dT2, l1):
    """Oracle: the corrected paper closed form, y1 = th_A x1 + c dT1 x1^2/2 (paper y = -ours)."""
    l2 = L - l1
    th_c, th_a = paper_thetas_corrected(dT1, dT2, l1, l2, C)
    x1 = np.linspace(0, l1, 9)  # from A
    x2 = np.linspace(0, l2, 9)  # from C
    y_paper_1 = th_a * x1 + C * dT1 * x1**2 / 2
    y_paper_2 = th_c * x2 + C * dT2 * x2**2 / 2
    stations = np.concatenate([x1, L - x2])
    S = influence_matrix(stations, [0.0, l1, L], P.thermal_expansion_per_K, P.beam_depth_m)
    y = S @ np.array([dT1, dT2])
    scale = np.max(np.abs(y))
    assert scale > 0
    np.testing.assert_allclose(y, -np.concatenate([y_paper_1, y_paper_2]), rtol=0,
                               atol=1e-12 * scale)
    y_b = -(th_a * l1 + C * dT1 * l1**2 / 2)
    assert y[8] == pytest.approx(y_b, rel=1e-12)
    # both closed-form branches meet at B (continuity of deflection)
    assert y_paper_1[-1] == pytest.approx(y_paper_2[-1], rel=1e-12)


def test_paper_printed_theta_c_has_a_typo():
    """Oracle: Roark uniform bow; the printed theta_C fails it, the corrected one passes."""
    dT, l1, l2 = 10.0, 2.0, 4.0
    # paper sign: y = c dT x (x - L)/2, so the end slope at C (x2 from C) is -c dT L/2
    expected = -C * dT * (l1 + l2) / 2
    th_c, _ = paper_thetas_corrected(dT, dT, l1, l2, C)
    assert th_c == pytest.approx(expected, rel=1e-12)
    printed = paper_theta_c_as_printed(dT, dT, l1, l2, C)
    assert abs(printed - expected) > 0.5 * abs(expected)
    # and the printed form is not even linear in dT
    assert paper_theta_c_as_printed(2 * dT, 2 * dT, l1, l2, C) != pytest.approx(2 * printed)


# ----- 2c: brute-force integration of the curvature --------------------------
def brute_force_deflection(edges, dT, stations, n_grid=20000):
    """Integrate y'' = -c dT(x) twice on a fine grid holding edges and stations, then
    add the linear function that enforces y(0) = y(L) = 0."""
    grid = np.unique(np.concatenate([np.linspace(0, L, n_grid + 1), edges, stations]))
    mids = 0.5 * (grid[:-1] + grid[1:])
    element = np.clip(np.searchsorted(edges, mids) - 1, 0, len(dT) - 1)
    kappa = -C * np.asarray(dT)[element]
    slope = np.concatenate([[0.0], np.cumsum(kappa * np.diff(grid))])  # exact, piecewise const
    y = cumulative_trapezoid(slope, grid, initial=0.0)  # exact for piecewise-linear slope
    y -= y[-1] * grid / L
    return np.interp(stations, grid, y)


def test_influence_matrix_matches_brute_force_curvature_integration():
    """Oracle: direct double integration of the piecewise-constant curvature, N = 5."""
    rng = np.random.default_rng(42)
    for edges in (np.linspace(0, L, 6), np.concatenate([[0.0], np.sort(rng.uniform(0, L, 4)),
                                                         [L]])):
        dT = rng.uniform(-15, 15, 5)
        stations = np.concatenate([rng.uniform(0, L, 20), DeflectionModel(P).stations_m])
        S = influence_matrix(stations, edges, P.thermal_expansion_per_K, P.beam_depth_m)
        y = S @ dT
        ref = brute_force_deflection(edges, dT, stations)
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))


def test_deflection_model_matches_brute_force_from_nodes():
    """Oracle: node differentials averaged by hand over elements, then integrated directly."""
    model = DeflectionModel(P)
    rng = np.random.default_rng(5)
    d_nodes = rng.uniform(-10, 10, P.n_zones_per_half + 2)
    y = model.deflection(*halves(model, d_nodes))
    # element means of the piecewise-constant node field, by fine sampling
    h = P.element_length_m
    xs = (np.arange(600000) + 0.5) * L / 600000
    node_of_x = np.clip(np.floor(xs / h + 0.5).astype(int), 0, P.n_zones_per_half + 1)
    field = d_nodes[node_of_x]
    edges = np.linspace(0, L, 6)
    elem = np.searchsorted(edges, xs) - 1
    dT_el = np.array([field[elem == e].mean() for e in range(5)])
    np.testing.assert_allclose(model.element_differentials(*halves(model, d_nodes)), dT_el,
                               rtol=0, atol=1e-4)
    ref = brute_force_deflection(edges, dT_el, model.stations_m)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-5 * np.max(np.abs(ref)))


# ----- 2d: sign, linearity, symmetry -----------------------------------------
def test_upper_hotter_gives_upward_deflection():
    """Oracle: the sign convention of the paper and parameters.py (upper hotter -> hogging)."""
    model = DeflectionModel(P)
    n_nodes = P.n_zones_per_half + 2
    y = model.deflection(np.full(n_nodes, 700.0), np.full(n_nodes, 690.0))
    assert np.all(y > 0)
    y = model.deflection(np.full(n_nodes, 690.0), np.full(n_nodes, 700.0))
    assert np.all(y < 0)
    # a local hot spot on top lifts every station (positive influence everywhere)
    d = np.zeros(n_nodes)
    d[3] = 5.0
    assert np.all(model.deflection(*halves(model, d)) > 0)


def test_deflection_is_linear_and_depends_only_on_differential():
    """Oracle: superposition of thermal curvatures; a common temperature shift bows nothing."""
    model = DeflectionModel(P)
    rng = np.random.default_rng(8)
    n_nodes = P.n_zones_per_half + 2
    d1, d2 = rng.uniform(-10, 10, (2, n_nodes))
    y1 = model.deflection(*halves(model, d1))
    y2 = model.deflection(*halves(model, d2))
    y12 = model.deflection(*halves(model, 2.5 * d1 - 0.7 * d2))
    np.testing.assert_allclose(y12, 2.5 * y1 - 0.7 * y2, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(model.deflection(*halves(model, d1, base=400.0)), y1,
                               rtol=1e-9, atol=1e-15)


def test_mirrored_differential_gives_mirrored_deflection():
    """Oracle: mirror symmetry of a simply supported beam with equal elements."""
    model = DeflectionModel(P)
    n = P.n_zones_per_half
    d = np.random.default_rng(4).uniform(-10, 10, n + 2)
    y = model.deflection(*halves(model, d))
    ym = model.deflection(*halves(model, d[::-1]))
    np.testing.assert_allclose(ym[:n], y[:n][::-1], rtol=1e-12, atol=1e-18)
    assert ym[-1] == pytest.approx(y[-1], rel=1e-12)


# ----- 2e: overlap weights, nodes_from_zones, batch --------------------------
def test_overlap_weights_rows_sum_to_one_and_preserve_uniform_fields():
    """Oracle: a length-weighted mean of a constant is that constant."""
    for n_el in (1, 3, 5, 7, 13):
        model = DeflectionModel(P, BeamGeometry(n_el))
        assert model.weights.shape == (n_el, P.n_zones_per_half + 2)
        assert np.all(model.weights >= 0)
        np.testing.assert_allclose(model.weights.sum(axis=1), 1.0, rtol=1e-14)
        n_nodes = P.n_zones_per_half + 2
        dT_el = model.element_differentials(np.full(n_nodes, 707.0), np.full(n_nodes, 700.0))
        np.testing.assert_allclose(dT_el, 7.0, rtol=1e-12)
    rng = np.random.default_rng(1)
    node_edges = np.concatenate([[0.0], np.sort(rng.uniform(0, L, 9)), [L]])
    el_edges = np.concatenate([[0.0], np.sort(rng.uniform(0, L, 4)), [L]])
    W = overlap_weights(node_edges, el_edges)
    np.testing.assert_allclose(W.sum(axis=1), 1.0, rtol=1e-14)
    # brute force: fraction of each element's sample points that fall in each node cell
    xs = (np.arange(1_000_000) + 0.5) * L / 1_000_000
    node = np.searchsorted(node_edges, xs) - 1
    elem = np.searchsorted(el_edges, xs) - 1
    counts = np.zeros_like(W)
    np.add.at(counts, (elem, node), 1.0)
    np.testing.assert_allclose(W, counts / counts.sum(axis=1, keepdims=True), rtol=0, atol=1e-5)


def test_nodes_from_zones_pads_ends_with_neighbours():
    """Oracle: zero-gradient (Neumann) estimate of the unheated end cells."""
    n = P.n_zones_per_half
    tz = 600.0 + np.arange(2 * n, dtype=float)
    up, lo = DeflectionModel.nodes_from_zones(tz, n)
    assert up.shape == lo.shape == (n + 2,)
    np.testing.assert_array_equal(up[1:-1], tz[:n])
    np.testing.assert_array_equal(lo[1:-1], tz[n:])
    assert (up[0], up[-1], lo[0], lo[-1]) == (tz[0], tz[n - 1], tz[n], tz[-1])
    batch = np.stack([tz, tz + 1.0, tz[::-1]], axis=1)
    ub, lb = DeflectionModel.nodes_from_zones(batch, n)
    for r in range(3):
        u1, l1 = DeflectionModel.nodes_from_zones(batch[:, r], n)
        np.testing.assert_array_equal(ub[:, r], u1)
        np.testing.assert_array_equal(lb[:, r], l1)


def test_deflection_batch_equals_loop():
    """Oracle: runs are independent columns (trailing runs axis)."""
    p, _ = preset()
    model = DeflectionModel(p)
    rng = np.random.default_rng(12)
    tu = rng.uniform(500, 800, (p.n_zones_per_half + 2, 6))
    tl = rng.uniform(500, 800, (p.n_zones_per_half + 2, 6))
    yb = model.deflection(tu, tl)
    eb = model.element_differentials(tu, tl)
    assert yb.shape == (model.n_stations, 6)
    for r in range(6):
        np.testing.assert_allclose(yb[:, r], model.deflection(tu[:, r], tl[:, r]), rtol=1e-13,
                                   atol=1e-18)
        np.testing.assert_allclose(eb[:, r], model.element_differentials(tu[:, r], tl[:, r]),
                                   rtol=1e-13, atol=1e-12)
