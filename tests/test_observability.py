"""The controllability/observability study (``orchestration.analysis.observability``)
against oracles: hand-derived Gramians and Hankel singular values, the Lyapunov
equations, steady gains against a long exact simulation of the thermal model, the
observer's error recursion against the controller's own observer stepped on a varied
plant, and the sensor-set searches against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from orchestration.analysis import observability as ob
from turbineshell.core import DeflectionModel, PlantConditions, ThermalModel, preset
from turbineshell.core.observer import ThermocoupleCheck, observer_design
from turbineshell.scenarios import variability

METHODS = ["scipy"] + (["control"] if ob.control is not None and ob.HAVE_SLYCOT else [])


@pytest.fixture(scope="module")
def setup():
    params, profile = preset()
    return params, profile, ob.linear_plant(params, profile)


# ------------------------------------------------------------------ Gramians, by hand
@pytest.mark.parametrize("method", METHODS)
def test_scalar_gramians_match_the_closed_form(method):
    a, b, c = 0.3, 2.0, 5.0  # dx/dt = -a x + b u, y = c x
    A = np.array([[-a]])
    assert ob.gramian(A, np.array([[b]]), "c", method)[0, 0] == pytest.approx(b**2 / (2 * a))
    assert ob.gramian(A, np.array([[c]]), "o", method)[0, 0] == pytest.approx(c**2 / (2 * a))


@pytest.mark.parametrize("method", METHODS)
def test_two_state_gramian_matches_the_closed_form(method):
    # diagonal A: W_ij = int e^{-(a_i + a_j) t} b_i b_j dt = b_i b_j / (a_i + a_j)
    a, b = np.array([0.5, 2.0]), np.array([1.0, 3.0])
    W = ob.gramian(np.diag(-a), b[:, None], "c", method)
    assert W == pytest.approx(np.outer(b, b) / (a[:, None] + a[None, :]), rel=1e-12)


def test_an_unstable_system_has_no_gramian():
    with pytest.raises(ValueError, match="Hurwitz"):
        ob.gramian(np.array([[0.1]]), np.array([[1.0]]))


def test_first_order_hankel_singular_value_is_gain_over_two_poles():
    a, b, c = 0.25, 3.0, 0.5  # G(s) = b c / (s + a): one HSV, |b c| / (2 a)
    hsv = ob.hankel_singular_values(np.array([[-a]]), np.array([[b]]), np.array([[c]]))
    assert hsv == pytest.approx([abs(b * c) / (2 * a)])


def test_the_plant_gramians_solve_their_lyapunov_equations(setup):
    _, _, plant = setup
    Wc = ob.gramian(plant.A, plant.B, "c")
    C = plant.sensor_matrix()
    Wo = ob.gramian(plant.A, C, "o")
    assert ob.lyapunov_residual(plant.A, plant.B, Wc, "c") < 1e-10
    assert ob.lyapunov_residual(plant.A, C, Wo, "o") < 1e-10
    assert np.linalg.eigvalsh(Wc).min() > 0  # every state reachable from the heaters


def test_the_mid_span_output_energy_is_the_integral_of_the_squared_impulse_response(setup):
    _, _, plant = setup
    z = 4  # zone 5
    h2_sq = plant.c_mid @ ob.gramian(plant.A, plant.B[:, [z]], "c") @ plant.c_mid
    # independent: trapezoid sum of the exactly sampled impulse response, fine steps
    # while the blanket (85 s) settles, then coarser, to 3000 h
    x, total, t = plant.B[:, z].copy(), 0.0, 0.0
    for dt, until_h in ((5.0, 10.0), (120.0, 3000.0)):
        phi = ob.discretise(plant.A, plant.B[:, [z]], dt)[0]
        while t < until_h * 3600 - 1e-6:
            x_next = phi @ x
            total += 0.5 * dt * ((plant.c_mid @ x) ** 2 + (plant.c_mid @ x_next) ** 2)
            x, t = x_next, t + dt
    assert total == pytest.approx(h2_sq, rel=2e-3)


# ------------------------------------------------------------------ zone authority
def _simulate_mid_span(params, zone: int, hours: float, dt_s: float) -> float:
    """Mid-span deflection after ``hours`` with heater ``zone`` (0-based) on, from the
    ambient steady state, by the core's exact stepping [m]."""
    model = ThermalModel(params)
    lay = model.layout
    x = np.zeros(lay.n_states)
    x[: lay.n_temperatures] = params.ambient_temperature_K
    on = np.zeros(params.n_zones)
    on[zone] = 1.0
    for _ in range(int(round(hours * 3600 / dt_s))):
        x = model.step(x, on, dt_s)
    defl = DeflectionModel(params).deflection(x[lay.upper], x[lay.lower])
    return float(defl[-1])


@pytest.mark.parametrize("zone", [0, 4, 12, 16])  # zones 1, 5, 13, 17
def test_steady_gain_matches_a_long_simulation_and_the_sign_is_the_models(setup, zone):
    params, _, plant = setup
    dc = ob.dc_gain(plant.A, plant.B, plant.c_mid)[0, zone]
    sim = _simulate_mid_span(params, zone, 4000.0, 40 * 3600.0)  # 27 slowest time constants
    assert dc == pytest.approx(sim, rel=1e-6)
    # the sign from the simulation, not assumed: upper heats up (hog), lower down
    assert (sim > 0) == (zone < params.n_zones_per_half)


def test_one_hour_response_matches_the_simulation(setup):
    params, _, plant = setup
    auth = ob.zone_authority(plant)
    sim = _simulate_mid_span(params, 5, 1.0, 60.0)
    assert auth["step_1h_m"][5] == pytest.approx(sim, rel=1e-8)


def test_layouts_keep_the_authority_they_should(setup):
    params, _, plant = setup
    target = plant.c_stations @ np.linspace(1.0, 2.0, plant.n_states)  # any profile
    rows = {r["layout"]: r for r in ob.layout_study(plant, target)}
    dc = ob.dc_gain(plant.A, plant.B, plant.c_mid)[0]
    n = params.n_zones_per_half
    drop = rows["drop station 3 (zones 3, 13)"]
    assert drop["up_kept"] == pytest.approx(1 - dc[2] / dc[:n].sum())
    assert drop["down_kept"] == pytest.approx(1 - dc[n + 2] / dc[n:].sum())
    assert rows["merge stations 4+5"]["up_kept"] == pytest.approx(1.0)
    # the station profile has as many degrees of freedom as the beam has elements
    assert rows["all 10 stations"]["rank"] == DeflectionModel(params).geometry.n_elements
    assert rows["all 10 stations"]["fit_residual"] < 1e-9


# ------------------------------------------------------------------ sensor sets
@pytest.mark.slow
def test_dropping_a_thermocouple_never_lowers_the_covariance_error(setup):
    _, _, plant = setup
    crit = ob.covariance_criterion(plant, ob.Q_K, ob.R_K)
    full = tuple(range(20))
    rng = np.random.default_rng(1)
    nested = [full]
    for drop in rng.permutation(20)[:6]:
        nested.append(tuple(s for s in nested[-1] if s != drop))
    worst, mid = crit(nested + [()])
    assert np.all(np.diff(worst) >= -1e-12) and np.all(np.diff(mid) >= -1e-15)
    singles, _ = crit([tuple(s for s in full if s != d) for d in full])
    assert np.all(singles > worst[0])


def test_no_sensor_is_the_open_loop_predictor(setup):
    _, _, plant = setup
    P = ob.prior_covariance(plant.phi, [], ob.Q_K, ob.R_K)
    assert np.abs(plant.phi @ P @ plant.phi.T + ob.Q_K**2 * np.eye(plant.n_states) - P
                  ).max() < 1e-12


@pytest.mark.slow
def test_the_minimal_set_meets_the_bound_and_one_fewer_breaks_it(setup):
    _, _, plant = setup
    q, bound = 0.1, 2.0  # a q at which the bound binds (at the default q it does not)
    universe = np.array([0, 2, 4, 6, 8, 10, 13, 16, 19])  # 9 of the 20, to keep it fast
    full = ob.covariance_criterion(plant, q, ob.R_K)

    def crit(subsets):
        return full([tuple(universe[list(s)]) for s in subsets])
    elim = ob.backward_elimination(crit, len(universe), bound)
    s = elim.minimal
    assert s is not None and 0 < len(s) < len(universe)
    worst, _ = crit([s])
    assert worst[0] <= bound
    after, _ = crit([tuple(x for x in s if x != d) for d in s])
    assert after.min() > bound
    # the elimination path is nested, one sensor at a time, down to none
    assert len(elim.path) == len(universe) + 1 and elim.path[-1] == ()
    for a, b in itertools.pairwise(elim.path):
        assert set(b) < set(a) and len(a) - len(b) == 1


def _additive(weights):
    """A synthetic criterion: the worst error is the summed weight of the dropped sensors."""
    def evaluate(subsets):
        w = np.array([weights.sum() - weights[list(s)].sum() for s in subsets])
        return w, w
    return evaluate


def test_greedy_elimination_on_an_additive_criterion_is_exact():
    weights = np.array([0.5, 0.1, 0.3, 0.9, 0.2, 0.05])
    elim = ob.backward_elimination(_additive(weights), 6, bound_K=0.7)
    # the cheapest first: 0.05, 0.1, 0.2, 0.3 (0.65) and then 0.5 would pass 0.7
    assert set(elim.minimal) == {0, 3}
    assert elim.first_drop == pytest.approx(weights)


def test_exhaustive_and_swap_search_agree_with_brute_force():
    rng = np.random.default_rng(3)
    M = rng.uniform(0, 1, (7, 7))

    def evaluate(subsets):  # a non-additive criterion
        w = np.array([M[np.ix_(sorted(set(range(7)) - set(s)), list(s))].sum()
                      + 3 * (7 - len(s)) if len(s) else 100.0 for s in subsets])
        return w, w
    combos = list(itertools.combinations(range(7), 3))
    best = min(combos, key=lambda s: evaluate([s])[0][0])
    w, s, count = ob.exhaustive_best(evaluate, 7, 3, chunk=4)
    assert s == best and count == len(combos)
    kept = (0, 1, 2)
    swaps = [tuple(sorted(set(kept) - {a} | {b})) for a in kept for b in range(3, 7)]
    bw, bs, n = ob.swap_check(evaluate, kept, 7)
    assert n == 12 and bs == min(swaps, key=lambda x: evaluate([x])[0][0])


def test_observability_measures_see_what_the_sensors_see(setup):
    _, _, plant = setup
    full = ob.observability_measures(plant, range(20))
    assert full["rank"] == plant.n_states and full["weakest_mode_gain"] > 0
    assert ob.observability_measures(plant, [])["rank"] == 0


# ------------------------------------------------------------------ variability criterion
def test_error_recursion_matches_the_controllers_observer_on_a_varied_plant(setup):
    """The criterion's error recursion against ThermocoupleCheck (the controller's
    observer, thresholds out of reach) stepped on a varied plant by ThermalModel."""
    params, profile, plant = setup
    steps, seed = 600, 7  # 10 h
    rng = np.random.default_rng(0)
    heaters = (rng.uniform(size=(steps, 20)) < 0.1).astype(float)
    w = ob.model_mismatch(params, plant, heaters, draws=1, seed=seed)
    worst, mid = ob.mismatch_criterion(plant, w, ob.Q_K, ob.R_K)([tuple(range(20))])

    cond = variability(seed, 1, 20)
    model = ThermalModel(params, cond)
    x = model.initial_state(profile)[:, 0]
    check = ThermocoupleCheck(observer_design(params, profile, ob.SAMPLE_PERIOD_S, ob.Q_K,
                                              ob.R_K), 1e9, 1, 0.0, 1e9)
    lay, err, err_mid = model.layout, 0.0, 0.0
    check.update(x[lay.zone_nodes][:, None], np.zeros((20, 1), bool), 0.0)
    for k in range(steps):
        x = model.step(x, heaters[k], ob.SAMPLE_PERIOD_S)
        check.update(x[lay.zone_nodes][:, None], heaters[k][:, None] > 0.5, 0.0)
        e = x[: lay.n_temperatures] - check.estimate_K[:, 0]
        err = max(err, np.abs(e[lay.zone_nodes]).max())
        err_mid = max(err_mid, abs(plant.c_mid @ e))
    assert err > 0.01  # the draw does differ from the nominal plant
    assert worst[0] == pytest.approx(err, rel=1e-6)
    assert mid[0] == pytest.approx(err_mid, rel=1e-6)


def test_the_nominal_plant_has_no_model_error(setup, monkeypatch):
    params, _, plant = setup
    monkeypatch.setattr("turbineshell.scenarios.variability",
                        lambda seed, draw, n_zones=20, key=(): PlantConditions(n_zones=n_zones))
    w = ob.model_mismatch(params, plant, np.ones((50, 20)), draws=1)
    assert np.abs(w).max() < 1e-9


# ------------------------------------------------------------------ command line
@pytest.mark.parametrize("argv", [["--bound-K", "-1"], ["--draws", "101"], ["--q-K", "0"],
                                  ["--sample-period-s", "7"]])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        ob.main(argv)
    assert exc.value.code == ob.EXIT_USAGE
    err = capsys.readouterr().err
    assert "is outside" in err or "does not divide" in err
