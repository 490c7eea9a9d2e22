"""Tests of the shell thermal network against independent physics oracles."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from turbineshell.core import (
    DeflectionModel,
    PlantConditions,
    ShellParameters,
    ThermalModel,
    preset,
    thermal,
)

T0 = 600.0  # base temperature of the analytic tests [K]


# ----- helpers ---------------------------------------------------------------
def conduction_only_params(m: int) -> ShellParameters:
    """Shell with axial conduction as the only heat path (pure heat equation per half)."""
    return ShellParameters(
        n_zones_per_half=m,
        interhalf_conductance_W_per_m_K=0.0,
        rotor_conductance_W_per_m_K=0.0,
        blanket_contact_conductance_W_per_K=0.0,
        blanket_loss_upper_W_per_K=0.0,
        lower_loss_profile=(1.0,) * m,
        end_loss_W_per_K=0.0,
        heater_power_W=0.0,
    )


def cosine_state(model: ThermalModel, amplitude: float, mode: int) -> np.ndarray:
    """State with both halves at T0 + a cos(k pi x / L); blankets and rotor at T0."""
    p, lay = model.params, model.layout
    x = np.zeros((lay.n_states, 1))
    x[: lay.n_temperatures] = T0
    shape = T0 + amplitude * np.cos(mode * np.pi * p.node_positions_m / p.span_m)
    x[lay.upper, 0] = shape
    x[lay.lower, 0] = shape
    return x


def diffusivities(p: ShellParameters) -> tuple[float, float]:
    """alpha = kA / (mass per length * c_p) of the upper and lower half [m^2/s]."""
    ka, cp = p.axial_conduction_W_m_per_K, p.specific_heat_J_per_kg_K
    return ka / (p.mass_per_length_upper_kg_per_m * cp), ka / (
        p.mass_per_length_lower_kg_per_m * cp
    )


def cosine_decay(m: int, t_s: float, amplitude: float = 50.0, mode: int = 1):
    """Step the conduction-only shell from a cosine mode; return (params, upper, lower)."""
    p = conduction_only_params(m)
    model = ThermalModel(p)
    x = model.step(cosine_state(model, amplitude, mode), np.zeros((p.n_zones, 1)), t_s)
    return p, x[model.layout.upper, 0], x[model.layout.lower, 0]


def cosine_error(m: int, t_s: float, amplitude: float = 50.0) -> float:
    """Max error of the first cosine mode against the continuous heat-equation solution [K]."""
    p, up, lo = cosine_decay(m, t_s, amplitude)
    xn, L = p.node_positions_m, p.span_m
    errs = []
    for temps, alpha in zip((up, lo), diffusivities(p), strict=True):
        exact = T0 + amplitude * np.cos(np.pi * xn / L) * np.exp(-alpha * np.pi**2 * t_s / L**2)
        errs.append(np.max(np.abs(temps - exact)))
    return max(errs)


def effective(cmd: np.ndarray, cond: PlantConditions) -> np.ndarray:
    """Effective heater state computed here from the fault definitions (stuck wins)."""
    failed = np.asarray(cond.heater_failed)
    stuck = np.asarray(cond.heater_stuck_on)
    return ((cmd & ~failed) | stuck).astype(float)


def varied_conditions(n_zones: int = 20, seed: int = 7) -> PlantConditions:
    """Non-nominal plant: heater faults plus every factor off unity."""
    rng = np.random.default_rng(seed)
    contact = rng.uniform(0.5, 1.5, n_zones)
    contact[8] = 20.0
    failed = np.zeros(n_zones, bool)
    failed[[2, 11, 17]] = True
    stuck = np.zeros(n_zones, bool)
    stuck[6] = True
    return PlantConditions(
        n_zones=n_zones,
        heater_failed=tuple(failed),
        heater_stuck_on=tuple(stuck),
        contact_resistance_factor=tuple(contact),
        ambient_loss_factor=tuple(rng.uniform(0.75, 1.25, n_zones)),
        loss_lower_factor=2.0,
        loss_upper_factor=1.3,
        rotor_htc_factor=0.8,
        interhalf_htc_factor=1.2,
        axial_conduction_factor=0.9,
    )


# ----- 1a: analytic heat-equation decay -------------------------------------
T_DECAY = 100 * 3600.0


def test_cosine_mode_matches_continuous_solution_m10():
    """Oracle: T0 + a cos(pi x/L) exp(-alpha pi^2 t/L^2) solves the Neumann heat equation."""
    err = cosine_error(10, T_DECAY)
    # leading truncation error a*alpha*t*(pi/L)^2*(pi h/L)^2/12*exp(.) is about 0.1 K here
    assert err < 0.2
    assert err < 0.01 * 50.0


def test_cosine_mode_is_exact_discrete_eigenvector():
    """Oracle: cos(k pi j/(m+1)) is an eigenvector of the half-cell Neumann Laplacian.

    Its eigenvalue is -(4 alpha/h^2) sin^2(k pi h / (2L)); this checks the half-cell
    ends (a full-cell end would not keep the cosine shape).
    """
    for mode in (1, 2, 3):
        p, up, lo = cosine_decay(10, T_DECAY, 50.0, mode)
        h, L, xn = p.element_length_m, p.span_m, p.node_positions_m
        for temps, alpha in zip((up, lo), diffusivities(p), strict=True):
            rate = 4 * alpha / h**2 * np.sin(mode * np.pi * h / (2 * L)) ** 2
            exact = T0 + 50.0 * np.cos(mode * np.pi * xn / L) * np.exp(-rate * T_DECAY)
            np.testing.assert_allclose(temps, exact, rtol=0, atol=1e-9)


def test_cosine_mode_second_order_convergence():
    """Oracle: the 3-point Laplacian is O(h^2): log-log slope of the error is 2 +- 0.1."""
    ms = np.array([10, 20, 40, 80])
    h = 6.0 / (ms + 1)
    errs = np.array([cosine_error(int(m), T_DECAY) for m in ms])
    assert np.all(np.diff(errs) < 0)
    order = np.polyfit(np.log(h), np.log(errs), 1)[0]
    assert order == pytest.approx(2.0, abs=0.1)


def test_second_cosine_mode_decays_faster():
    """Oracle: mode k decays like exp(-k^2 alpha pi^2 t / L^2): mode 2 is 4x faster in rate."""
    p, up1, lo1 = cosine_decay(40, T_DECAY, 50.0, 1)
    _, up2, lo2 = cosine_decay(40, T_DECAY, 50.0, 2)
    L = p.span_m
    for t1, t2, alpha in zip((up1, lo1), (up2, lo2), diffusivities(p), strict=True):
        amp1, amp2 = (t1[0] - T0) / 50.0, (t2[0] - T0) / 50.0
        assert 0 < amp2 < amp1 < 1
        rate1, rate2 = -np.log(amp1) / T_DECAY, -np.log(amp2) / T_DECAY
        assert rate2 / rate1 == pytest.approx(4.0, rel=0.01)
        assert rate2 == pytest.approx(4 * alpha * np.pi**2 / L**2, rel=0.01)


# ----- 1b: energy balance ----------------------------------------------------
def test_energy_balance_300h_switching_heaters_with_faults():
    """Oracle: first law, heater energy = stored-energy change + losses (1e-9 relative)."""
    p, prof = preset()
    cond = varied_conditions(p.n_zones)
    model = ThermalModel(p, cond)
    lay = model.layout
    cap = thermal.heat_capacities(p)
    dt, n_steps = 60.0, 300 * 60
    rng = np.random.default_rng(2024)
    x = model.initial_state(prof)
    e0 = cap @ x[: lay.n_temperatures, 0]
    heater_energy = 0.0
    for _ in range(n_steps):
        cmd = rng.random(p.n_zones) < 0.45
        u = effective(cmd, cond)
        np.testing.assert_array_equal(model.effective_heaters(cmd[:, None])[:, 0], u)
        heater_energy += u.sum() * p.heater_power_W * dt
        x = model.step(x, u[:, None], dt)
    stored = cap @ x[: lay.n_temperatures, 0] - e0
    losses = x[lay.loss_energy, 0]
    assert heater_energy > 1e10
    assert losses > 0
    assert abs(heater_energy - (stored + losses)) <= 1e-9 * heater_energy
    assert x[lay.heater_energy, 0] == pytest.approx(heater_energy, rel=1e-12)


# ----- 1c: independent integrators -------------------------------------------
def heater_schedule(n_steps: int, n_zones: int, seed: int) -> np.ndarray:
    """Deterministic pseudo-random heater pattern, one column per step."""
    return (np.random.default_rng(seed).random((n_zones, n_steps)) < 0.5).astype(float)


def exact_trajectory(model: ThermalModel, x0: np.ndarray, sched: np.ndarray, dt: float):
    """Temperatures after each step from ThermalModel.step."""
    x, out = x0.copy(), []
    for k in range(sched.shape[1]):
        x = model.step(x, sched[:, k : k + 1], dt)
        out.append(x[:, 0].copy())
    return np.array(out)


@pytest.mark.parametrize(
    ("dt", "n_steps"),
    [
        pytest.param(600.0, 18, id="3h-10min"),
        pytest.param(60.0, 720, id="12h-1min", marks=pytest.mark.slow),
    ],
)
def test_exact_step_matches_radau(dt, n_steps):
    """Oracle: scipy Radau (rtol 1e-12, exact Jacobian) restarted at every heater switching."""
    p, prof = preset()
    cond = varied_conditions(p.n_zones)
    model = ThermalModel(p, cond)
    lay = model.layout
    A, B = thermal.continuous_system(p, cond)
    sched = heater_schedule(n_steps, p.n_zones, 11)
    x0 = model.initial_state(prof)
    ref = exact_trajectory(model, x0, sched, dt)
    atol = np.full(lay.n_states, 1e-10)
    atol[[lay.loss_energy, lay.heater_energy]] = 1e-4
    y = x0[:, 0].copy()
    nT = lay.n_temperatures
    worst = 0.0
    for k in range(n_steps):
        bv = B @ np.append(sched[:, k], 1.0)
        sol = solve_ivp(
            lambda _t, s, bv=bv: A @ s + bv, (0.0, dt), y, method="Radau",
            jac=A, rtol=1e-12, atol=atol,
        )
        assert sol.success
        y = sol.y[:, -1]
        worst = max(worst, np.max(np.abs(y[:nT] - ref[k, :nT])))
    assert worst < 1e-9  # observed ~5e-11 K
    np.testing.assert_allclose(y[nT:], ref[-1, nT:], rtol=1e-11)
    assert np.max(np.abs(y[:nT] - x0[:nT, 0])) > 1.0  # the state really moved


def rk4(A: np.ndarray, bv: np.ndarray, y: np.ndarray, t: float, h: float) -> np.ndarray:
    """Classical RK4 for dy/dt = A y + bv over [0, t] with step h."""
    f = lambda s: A @ s + bv  # noqa: E731
    for _ in range(round(t / h)):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def test_exact_step_matches_fine_rk4():
    """Oracle: hand-written RK4 with h = 0.25 s (|lambda h| < 0.003) over 20 switching steps."""
    p, prof = preset()
    cond = varied_conditions(p.n_zones)
    model = ThermalModel(p, cond)
    A, B = thermal.continuous_system(p, cond)
    dt, n_steps = 60.0, 20
    sched = heater_schedule(n_steps, p.n_zones, 5)
    x0 = model.initial_state(prof)
    ref = exact_trajectory(model, x0, sched, dt)
    y = x0[:, 0].copy()
    nT = model.layout.n_temperatures
    for k in range(n_steps):
        y = rk4(A, B @ np.append(sched[:, k], 1.0), y, dt, 0.25)
        # 1e-12 relative: the rounding of 4,800 RK4 steps on temperatures of ~800 K
        np.testing.assert_allclose(y[:nT], ref[k, :nT], rtol=1e-12, atol=0)


# ----- 1d: batch equals loop -------------------------------------------------
def batch_conditions(n_zones: int) -> list[PlantConditions]:
    """Six plants: nominal, heater faults only, and several matrix-changing variants."""
    nom = PlantConditions(n_zones=n_zones)
    return [
        nom,
        nom.with_zone("heater_failed", 3, True).with_zone("heater_failed", 14, True),
        nom.with_zone("heater_stuck_on", 7, True),
        nom.with_zone("contact_resistance_factor", 5, 20.0),
        replace(nom, loss_lower_factor=6.0),
        replace(varied_conditions(n_zones), rotor_htc_factor=1.25),
    ]


def assert_batch_equals_loop(batch, singles, xb, rng, n_steps=40, dt=120.0):
    """Step batch and singles with the same commands; compare each step and the trajectory.

    Each batched step is compared with the single-run step from the *same* state to
    1e-12 K (matmul vs einsum round-off is a few ulp); the separately propagated
    trajectories may drift apart by round-off only.
    """
    n_runs, nT = batch.n_runs, batch.layout.n_temperatures
    xs = [xb[:, r : r + 1].copy() for r in range(n_runs)]
    for _ in range(n_steps):
        cmd = rng.random((batch.layout.n_zones, n_runs)) < 0.5
        ub = batch.effective_heaters(cmd)
        xb_next = batch.step(xb, ub, dt)
        for r, s in enumerate(singles):
            u = s.effective_heaters(cmd[:, r : r + 1])
            np.testing.assert_array_equal(u, ub[:, r : r + 1])
            one = s.step(xb[:, r : r + 1], u, dt)
            np.testing.assert_allclose(xb_next[:nT, r], one[:nT, 0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(xb_next[nT:, r], one[nT:, 0], rtol=1e-14, atol=1e-6)
            xs[r] = s.step(xs[r], u, dt)
        xb = xb_next
    for r in range(n_runs):
        np.testing.assert_allclose(xb[:nT, r], xs[r][:nT, 0], rtol=0, atol=1e-10)
    return xb


def test_batch_of_mixed_conditions_equals_single_runs():
    """Oracle: runs are independent, so the batched step equals each run stepped alone."""
    p, prof = preset()
    conds = batch_conditions(p.n_zones)
    batch = ThermalModel(p, conds)
    assert batch.n_runs == 6
    assert batch.n_groups == 4
    assert batch.group_of_run[0] == batch.group_of_run[1] == batch.group_of_run[2]
    singles = [ThermalModel(p, c) for c in conds]
    xb = assert_batch_equals_loop(batch, singles, batch.initial_state(prof),
                                  np.random.default_rng(3))
    # the runs really differ (the batch is not six copies of one plant)
    assert np.min(np.ptp(xb[batch.layout.shell], axis=1)) > 0.1


def test_batch_with_shared_conditions_equals_single_runs():
    """Oracle: with one shared PlantConditions and n_runs=5, each column evolves alone."""
    p, prof = preset()
    cond = varied_conditions(p.n_zones)
    batch = ThermalModel(p, cond, n_runs=5)
    single = ThermalModel(p, cond)
    assert batch.n_runs == 5 and batch.n_groups == 1
    rng = np.random.default_rng(9)
    nT = batch.layout.n_temperatures
    xb = batch.initial_state(prof)
    xb[:nT] += rng.uniform(-20, 20, (nT, 5))
    assert_batch_equals_loop(batch, [single] * 5, xb, rng, dt=60.0)


# ----- 1e: faults and steady state -------------------------------------------
def run(model: ThermalModel, x: np.ndarray, cmd: np.ndarray, dt: float, n: int) -> np.ndarray:
    """Step ``n`` times with a constant command (faults applied by the model)."""
    for _ in range(n):
        x = model.step(x, model.effective_heaters(cmd), dt)
    return x


def test_failed_heater_never_delivers_power():
    """Oracle: an open-circuit heater is off whatever its command (equals commanding it off)."""
    p, prof = preset()
    nom = PlantConditions(n_zones=p.n_zones)
    failed = ThermalModel(p, nom.with_zone("heater_failed", 4, True))
    nominal = ThermalModel(p, nom)
    all_on = np.ones((p.n_zones, 1), bool)
    assert failed.effective_heaters(all_on)[3, 0] == 0.0
    assert failed.effective_heaters(~all_on).sum() == 0.0
    off4 = all_on.copy()
    off4[3] = False
    xf = run(failed, failed.initial_state(prof), all_on, 60.0, 120)
    xn = run(nominal, nominal.initial_state(prof), off4, 60.0, 120)
    np.testing.assert_array_equal(xf, xn)
    lay = failed.layout
    assert xf[lay.heater_energy, 0] == pytest.approx(19 * p.heater_power_W * 7200.0, rel=1e-12)


def test_stuck_heater_always_delivers_power_and_wins_over_failed():
    """Oracle: a welded relay is on whatever its command, also when marked failed."""
    p, prof = preset()
    nom = PlantConditions(n_zones=p.n_zones)
    cond = nom.with_zone("heater_stuck_on", 13, True).with_zone("heater_failed", 13, True)
    stuck = ThermalModel(p, cond)
    nominal = ThermalModel(p, nom)
    all_off = np.zeros((p.n_zones, 1), bool)
    assert stuck.effective_heaters(all_off)[12, 0] == 1.0
    assert stuck.effective_heaters(~all_off)[12, 0] == 1.0
    on13 = all_off.copy()
    on13[12] = True
    xs = run(stuck, stuck.initial_state(prof), all_off, 60.0, 120)
    xn = run(nominal, nominal.initial_state(prof), on13, 60.0, 120)
    np.testing.assert_array_equal(xs, xn)
    assert xs[stuck.layout.heater_energy, 0] == pytest.approx(p.heater_power_W * 7200.0)


def test_contact_resistance_slows_blanket_to_shell_transfer():
    """Oracle: 20x contact resistance keeps heat in the blanket: blanket hotter, shell cooler."""
    p, prof = preset()
    nom = PlantConditions(n_zones=p.n_zones)
    zone = 5
    models = [ThermalModel(p, nom), ThermalModel(p, nom.with_zone(
        "contact_resistance_factor", zone, 20.0))]
    cmd = np.zeros((p.n_zones, 1), bool)
    cmd[zone - 1] = True
    out = []
    for model in models:
        x = run(model, model.initial_state(prof), cmd, 60.0, 60)
        lay = model.layout
        out.append((x[lay.blankets][zone - 1, 0], x[lay.zone_nodes][zone - 1, 0]))
    (blanket_nom, shell_nom), (blanket_gap, shell_gap) = out
    assert blanket_gap > blanket_nom + 50.0
    assert shell_gap < shell_nom


def test_lower_loss_factor_cools_lower_half_faster():
    """Oracle: six times the lower-half losses make the lower half lose heat faster."""
    p, prof = preset()
    nom = PlantConditions(n_zones=p.n_zones)
    drops = []
    for cond in (nom, replace(nom, loss_lower_factor=6.0)):
        model = ThermalModel(p, cond)
        lay = model.layout
        x0 = model.initial_state(prof)
        x = run(model, x0, np.zeros((p.n_zones, 1), bool), 600.0, 6 * 24)
        drops.append((np.mean(x0[lay.upper] - x[lay.upper]),
                      np.mean(x0[lay.lower] - x[lay.lower])))
    (up_nom, lo_nom), (up_6, lo_6) = drops
    assert lo_6 > 2.0 * lo_nom
    assert lo_6 - lo_nom > up_6 - up_nom >= 0.0


def test_long_steps_reach_algebraic_steady_state():
    """Oracle: with constant heaters the state tends to the root of A_TT T + B_T [u;1] = 0."""
    p, prof = preset()
    cond = varied_conditions(p.n_zones)
    model = ThermalModel(p, cond)
    nT = model.layout.n_temperatures
    A, B = thermal.continuous_system(p, cond)
    cmd = (np.arange(p.n_zones) % 3 != 0)[:, None]
    u = model.effective_heaters(cmd)
    t_ss = np.linalg.solve(A[:nT, :nT], -B[:nT] @ np.append(u[:, 0], 1.0))
    # slowest mode ~1e-6 1/s: 40 steps of 1e7 s leave e^-400 of the transient
    x = run(model, model.initial_state(prof), cmd, 1e7, 40)
    # expm of the augmented matrix at dt = 1e7 s is only good to ~4e-9 relative
    np.testing.assert_allclose(x[:nT, 0], t_ss, rtol=2e-8, atol=0)
    # one more step of the same length is a fixed point
    np.testing.assert_allclose(model.step(x, u, 1e7)[:nT], x[:nT], rtol=1e-12)
    # heaters off and none stuck: everything ends at ambient
    nominal = ThermalModel(p)
    x = run(nominal, nominal.initial_state(prof), np.zeros_like(cmd), 1e7, 40)
    np.testing.assert_allclose(x[:nT, 0], p.ambient_temperature_K, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="dt_s"):
        model.step(x, u, 2e7)


# ----- 1f: network sanity ----------------------------------------------------
def test_conductance_matrix_symmetric_nonnegative():
    """Oracle: reciprocity of heat conduction (G = G^T >= 0, zero diagonal, g_amb >= 0)."""
    p, _ = preset()
    for cond in batch_conditions(p.n_zones):
        G, g_amb = thermal.conductances(p, cond)
        np.testing.assert_array_equal(G, G.T)
        assert np.all(G >= 0) and np.all(np.diag(G) == 0) and np.all(g_amb >= 0)
        lay = thermal.StateLayout(p.n_zones_per_half)
        # every blanket touches exactly its own shell element
        for z, node in enumerate(lay.zone_nodes):
            row = G[lay.blankets.start + z]
            assert np.flatnonzero(row).tolist() == [node]


def link_classes(lay: thermal.StateLayout) -> dict[str, list[tuple[int, int]]]:
    """Node pairs of each kind of link, built here from the documented state layout."""
    nn = lay.nodes_per_half
    blankets = range(lay.blankets.start, lay.blankets.stop)
    return {
        "axial": [(o + j, o + j + 1) for o in (0, nn) for j in range(nn - 1)],
        "interhalf": [(j, nn + j) for j in range(nn)],
        "rotor": [(i, lay.rotor) for i in range(2 * nn)],
        "contact": list(zip(blankets, lay.zone_nodes.tolist(), strict=True)),
    }


def test_conductance_values_and_factors_follow_documentation():
    """Oracle: parameters.py docs: per-metre values times cell length, factors scale links."""
    p, _ = preset()
    lay = thermal.StateLayout(p.n_zones_per_half)
    nn, n, h = lay.nodes_per_half, p.n_zones_per_half, p.element_length_m
    cell = np.full(nn, h)
    cell[[0, -1]] = h / 2
    links = link_classes(lay)
    G, g_amb = thermal.conductances(p, PlantConditions())
    for i, j in links["axial"]:
        assert G[i, j] == pytest.approx(p.axial_conduction_W_m_per_K / h)
    for j, (a, b) in enumerate(links["interhalf"]):
        assert G[a, b] == pytest.approx(p.interhalf_conductance_W_per_m_K * cell[j])
    for k, (a, b) in enumerate(links["rotor"]):
        assert G[a, b] == pytest.approx(p.rotor_conductance_W_per_m_K * cell[k % nn])
    for a, b in links["contact"]:
        assert G[a, b] == pytest.approx(p.blanket_contact_conductance_W_per_K)
    n_links = sum(len(v) for v in links.values())
    assert np.count_nonzero(G) == 2 * n_links  # no other links exist
    prof = np.asarray(p.lower_loss_profile)
    bl = lay.blankets.start
    np.testing.assert_allclose(g_amb[bl : bl + n], p.blanket_loss_upper_W_per_K)
    np.testing.assert_allclose(g_amb[bl + n : bl + 2 * n], p.blanket_loss_upper_W_per_K * prof)
    np.testing.assert_allclose(g_amb[[0, nn - 1]], p.end_loss_W_per_K)
    np.testing.assert_allclose(g_amb[[nn, 2 * nn - 1]], p.end_loss_W_per_K * prof[[0, -1]])
    assert np.count_nonzero(g_amb) == 2 * n + 4
    upper_amb = np.r_[0, nn - 1, bl : bl + n]
    lower_amb = np.r_[nn, 2 * nn - 1, bl + n : bl + 2 * n]
    nom = PlantConditions()
    f = 1.7
    cases = [
        (replace(nom, axial_conduction_factor=f), "axial", None),
        (replace(nom, interhalf_htc_factor=f), "interhalf", None),
        (replace(nom, rotor_htc_factor=f), "rotor", None),
        (nom.with_zone("contact_resistance_factor", 13, 1 / f), "contact13", None),
        (replace(nom, loss_upper_factor=f), None, upper_amb),
        (replace(nom, loss_lower_factor=f), None, lower_amb),
        (nom.with_zone("ambient_loss_factor", 4, f), None, np.r_[bl + 3]),
    ]
    for cond, link, amb_rows in cases:
        G1, g1 = thermal.conductances(p, cond)
        expect_G = np.ones_like(G)
        if link == "contact13":
            pairs = [links["contact"][12]]
        else:
            pairs = links.get(link, [])
        for a, b in pairs:
            expect_G[a, b] = expect_G[b, a] = f
        mask = G > 0
        np.testing.assert_allclose(G1[mask] / G[mask], expect_G[mask], rtol=1e-12)
        assert np.array_equal(G1 > 0, mask)
        expect_g = np.ones_like(g_amb)
        if amb_rows is not None:
            expect_g[amb_rows] = f
        amask = g_amb > 0
        np.testing.assert_allclose(g1[amask] / g_amb[amask], expect_g[amask], rtol=1e-12)


def test_adiabatic_unheated_network_conserves_energy():
    """Oracle: with no ambient loss and no heater, sum C T is invariant (1e-12 relative)."""
    p, prof = preset()
    p = replace(p, blanket_loss_upper_W_per_K=0.0, end_loss_W_per_K=0.0)
    cond = varied_conditions(p.n_zones)
    cond = replace(cond, heater_stuck_on=(False,) * p.n_zones)
    model = ThermalModel(p, cond)
    x = model.initial_state(prof)
    e0 = model.stored_energy(x)[0]
    x = run(model, x, np.zeros((p.n_zones, 1), bool), 3600.0, 300)
    # 5e-12 relative: the rounding of 300 exact steps of 1 h (their matrix exponentials)
    assert model.stored_energy(x)[0] == pytest.approx(e0, rel=5e-12)
    assert abs(x[model.layout.loss_energy, 0]) < 1e-12 * e0
    # and the temperatures have actually equalised (not a frozen state)
    nT = model.layout.n_temperatures
    assert np.ptp(x[:nT, 0]) < 0.01 * np.ptp(model.initial_state(prof)[:nT, 0])


# ----- 1g: uncontrolled cooldown calibration (paper Fig. 2) ------------------
def test_uncontrolled_cooldown_matches_paper_targets():
    """Oracle: paper Fig. 2 targets: near-zero start, U then reverse-U, 133 % peak-to-peak,
    and a 150 degC mean shell within the 5-9 days of natural cooldown of large HP/IP units
    (stepped here with ThermalModel.step, apart from orchestration.analysis.calibration)."""
    p, prof = preset()
    model = ThermalModel(p)
    lay = model.layout
    defl = DeflectionModel(p)
    cap_shell = thermal.heat_capacities(p)[lay.shell]
    x = model.initial_state(prof)
    off = np.zeros((p.n_zones, 1))
    ys, t_mean, rotor = [], [], []
    for _ in range(350 * 60 + 1):
        ys.append(defl.deflection(x[lay.upper], x[lay.lower])[:, 0])
        t_mean.append(cap_shell @ x[lay.shell, 0] / cap_shell.sum())
        rotor.append(x[lay.rotor, 0])
        x = model.step(x, off, 60.0)
    t_mean, rotor = np.array(t_mean), np.array(rotor)
    ys = np.array(ys[: 300 * 60 + 1])  # the paper's figure spans 298 h
    mid = ys[:, -1]
    y_max = np.max(np.abs(ys))
    # U first: the first excursion beyond 1 % of the peak is downward (lower half hotter)
    first = np.argmax(np.abs(mid) > 0.01 * y_max)
    assert mid[first] < 0
    assert abs(mid[1]) <= 0.05 * y_max  # near-zero deflection after the first step
    # then reverse-U: sign change, and the overall peak is upward at mid-span
    assert np.argmin(mid) < np.argmax(mid) and mid.min() < 0 < mid.max()
    assert ys.flat[np.argmax(np.abs(ys))] > 0
    assert mid.max() == pytest.approx(y_max, rel=0.05)
    p2p = (mid.max() - mid.min()) / y_max
    assert p2p == pytest.approx(1.33, abs=0.05)
    hours = np.arange(t_mean.size) / 60.0
    below = hours[t_mean < 423.15]
    assert below.size and 5 * 24.0 <= below[0] <= 9 * 24.0
    assert np.all(np.diff(rotor) < 0)
