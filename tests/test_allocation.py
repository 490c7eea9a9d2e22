"""The outer loop under lost authority (``allocation_rate_per_s``, the squared errors of the
mid-span and, weighted, of the stations) and the lower bound of any controller on a
plant's mid-span peak-to-peak (``core.limits``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from turbineshell.core import DeflectionModel, PlantConditions, ShellParameters, preset, rules
from turbineshell.core.closed_loop import simulate, uncontrolled_peak_m
from turbineshell.core.controller import (
    CascadedController,
    ControllerParameters,
    controller_preset,
)
from turbineshell.core.controller.parameters import BLANKET_LIMIT_OFF_K, MODE_OFF
from turbineshell.core.limits import (
    NoSchedule,
    block_system,
    midspan_row,
    schedule_bound,
    station_rows,
)
from turbineshell.core.thermal import ThermalModel

# The controllers here read held synthetic blankets, which do not rise when heated: the
# cutout is off (its fail-safe would read them as failed thermocouples, FAULT_BLANKET).
HELD = dict(sensor_check=False, blanket_limit_K=BLANKET_LIMIT_OFF_K)

HOUR = 3600.0
#: The mid-span loop under lost authority as the design study tries it (the study
#: admits none beside the shipped station loop: docs/controller-design.md).
MIDSPAN_LOOP = dict(allocation_rate_per_s=20.0 / 3600.0, allocation_proportional=4.0,
                    allocation_station_weight=0.0, allocation_min_zones_out=1)


def test_the_shares_move_the_midspan_by_the_gain_times_the_error():
    """Oracle: the least-norm solution of ``sum l_k c_k = g e``; the shares are
    proportional to the leverage and move the mid-span estimate by exactly ``g e``."""
    leverage = np.array([4.2e-6, 8.4e-6, 12.7e-6, 8.9e-6])
    squares = float(leverage @ leverage)
    shares = np.array([rules.allocation_share(lev * -2e-5, squares, 4.0) for lev in leverage])
    assert leverage @ shares == pytest.approx(4.0 * -2e-5)
    lstsq = np.linalg.lstsq(leverage[None, :], [4.0 * -2e-5], rcond=None)[0]
    np.testing.assert_allclose(shares, lstsq)


def test_a_latched_fault_hands_the_outer_loop_to_the_midspan():
    """Zone 15 fails open under a hogging estimate: before the latch each station's
    correction is its own (``K e + i``); after it, ``c - i`` is proportional to each
    station's leverage on the mid-span (zero at the stations that cannot move), and
    moves the mid-span estimate by the gain times its error (the thermocouple check
    off, the blankets at their zones' temperatures: the committed are the readings)."""
    cp = controller_preset(**HELD, **MIDSPAN_LOOP)
    n = cp.n_zones_per_half
    ctrl = CascadedController(cp)
    t = np.full((2 * n, 1), 600.0)
    t[:n] += 3.0  # the upper half hotter: a hog
    t[14] = 590.0  # zone 15 cold: its relay closes
    m = np.array(cp.midspan_map)
    y = np.full((n, 1), 2e-5)
    drawing = np.zeros((2 * n, 1), bool)
    for time_s in (0.0, 60.0, 120.0, 180.0):
        integral = ctrl.integral_K[:, 0].copy()
        cmd = ctrl.execute(t, y, drawing=drawing, t_blanket_K=t, time_s=time_s)
        drawing = cmd.copy()
        drawing[14] = False
        if time_s == 0.0:  # no fault yet: the station loop
            np.testing.assert_allclose(ctrl.correction_K[:, 0],
                                       (cp.gain_matrix @ -y)[:, 0] + integral)
    assert ctrl.fault_kind[14, 0] == 1
    share = ctrl.correction_K[:, 0] - integral
    lever = m[:n] - m[n:2 * n]
    error = -(m[:2 * n] @ t[:, 0])
    assert error < 0  # the estimate hogs
    assert lever @ share == pytest.approx(cp.allocation_proportional * error)
    moving = share != 0.0
    assert moving.sum() >= n // 2
    np.testing.assert_allclose(share[moving] / lever[moving], share[moving][0]
                               / lever[moving][0])


def _latch(cp, failed_zones, samples=4):
    """A controller run over a few samples of a hogging estimate with ``failed_zones``
    (0-based) drawing no power: ``(controller, integral before the last sample)``."""
    n = cp.n_zones_per_half
    ctrl = CascadedController(cp)
    t = np.full((2 * n, 1), 600.0)
    t[:n] += 3.0  # the upper half hotter: a hog
    t[list(failed_zones)] = 590.0  # cold: their relays close
    y = np.full((n, 1), 2e-5)
    drawing = np.zeros((2 * n, 1), bool)
    integral = None
    for k in range(samples):
        integral = ctrl.integral_K[:, 0].copy()
        cmd = ctrl.execute(t, y, drawing=drawing, t_blanket_K=t, time_s=60.0 * k)
        drawing = cmd.copy()
        drawing[list(failed_zones)] = False
    return ctrl, integral, t[:, 0]


def test_the_loop_takes_over_from_the_set_number_of_zones_out():
    """``allocation_min_zones_out = 2``: with one failed heater the station loop stays
    (the same corrections as without the loop under lost authority); with two, the
    correction less the integral is the gain times each moving station's descent of
    ``y_mid^2 + w sum_s y_s^2`` over their summed squared leverages, the descent from
    the estimate rows themselves (the thermocouple check off: the committed
    temperatures are the readings)."""
    loop = dict(allocation_rate_per_s=40.0 / 3600.0, allocation_proportional=4.0,
                allocation_station_weight=0.1, allocation_min_zones_out=2)
    cp = controller_preset(**HELD, **loop)
    station = controller_preset(**HELD)
    n = cp.n_zones_per_half
    one, _, _ = _latch(cp, [14])
    alone, _, _ = _latch(station, [14])
    assert one.fault_kind[14, 0] == 1
    np.testing.assert_array_equal(one.correction_K, alone.correction_K)
    two, integral, t = _latch(cp, [14, 15])
    assert (two.fault_kind[[14, 15], 0] == 1).all()
    share = two.correction_K[:, 0] - integral
    rows = cp.estimate_rows
    lever = rows[:, :n] - rows[:, n:2 * n]
    weights = np.r_[np.full(n, 0.1), 1.0]
    y = rows[:, :2 * n] @ t
    descent = -(lever * weights[:, None]).T @ y
    squares = weights @ lever ** 2
    moving = share != 0.0
    assert moving.sum() >= n // 2
    np.testing.assert_allclose(share[moving], 4.0 * descent[moving]
                               / squares[moving].sum(), rtol=1e-9)
    with pytest.raises(ValueError, match="allocation_min_zones_out"):
        controller_preset(allocation_min_zones_out=0)


def test_each_loop_counts_the_blankets_heat_by_its_own_gain():
    """Blankets 20 K above their zones: under lost authority (two zones out) the
    proportional part descends the weighted errors of the committed temperatures of
    ``allocation_prediction_gain`` (oracle: ``rules.committed_temperature`` zone by zone),
    whatever ``prediction_gain`` is; before the latch the station loop counts by
    ``prediction_gain`` alone."""
    loop = dict(allocation_rate_per_s=40.0 / 3600.0, allocation_proportional=4.0,
                allocation_station_weight=0.1, allocation_min_zones_out=2,
                **HELD)
    n = 10
    t = np.full((2 * n, 1), 600.0)
    t[:n] += 3.0
    t[[14, 15]] = 590.0
    hot = t + 20.0
    y = np.full((n, 1), 2e-5)

    def latched(**gains):
        cp = controller_preset(**loop, **gains)
        ctrl = CascadedController(cp)
        drawing = np.zeros((2 * n, 1), bool)
        corrections = []
        for k in range(4):
            integral = ctrl.integral_K[:, 0].copy()
            cmd = ctrl.execute(t, y, drawing=drawing, t_blanket_K=hot, time_s=60.0 * k)
            corrections.append(ctrl.correction_K[:, 0].copy())
            drawing = cmd.copy()
            drawing[[14, 15]] = False
        assert (ctrl.fault_kind[[14, 15], 0] == 1).all()
        return cp, corrections, integral

    cp, a, integral = latched(prediction_gain=0.0, allocation_prediction_gain=1.5)
    _, b, _ = latched(prediction_gain=3.0, allocation_prediction_gain=1.5)
    _, c, _ = latched(prediction_gain=0.0, allocation_prediction_gain=0.0)
    np.testing.assert_allclose(a[-1], b[-1], rtol=1e-12)  # prediction_gain: not here
    assert not np.allclose(a[-1], c[-1])  # its own gain: here
    assert not np.allclose(a[0], b[0])  # before the latch: the station loop's gain
    shares, rise, pulses, decay = cp.blanket_heat
    committed = np.array([rules.committed_temperature(
        t[z, 0], hot[z, 0], shares[z // n], rise, 1.5, False, False, pulses[z // n], decay)
        for z in range(2 * n)])
    rows = cp.estimate_rows
    lever = rows[:, :n] - rows[:, n:2 * n]
    weights = np.r_[np.full(n, 0.1), 1.0]
    descent = -(lever * weights[:, None]).T @ (rows[:, :2 * n] @ committed)
    squares = weights @ lever ** 2
    share = a[-1] - integral
    moving = share != 0.0
    assert moving.sum() >= n // 2
    np.testing.assert_allclose(share[moving], 4.0 * descent[moving]
                               / squares[moving].sum(), rtol=1e-9)


def test_the_estimate_rows_are_the_deflection_models():
    """The controller's estimate rows against the deflection model itself, at every
    station and the mid-span: zone readings with the end cells equal to their
    neighbours, plus the end cells' own columns."""
    cp = controller_preset()
    n = cp.n_zones_per_half
    rows = cp.estimate_rows
    m = np.array(cp.midspan_map)
    np.testing.assert_array_equal(m, rows[-1])
    rng = np.random.default_rng(3)
    t_zone = 600.0 + 20.0 * rng.standard_normal(2 * n)
    defl = DeflectionModel(ShellParameters())
    upper, lower = defl.nodes_from_zones(t_zone, n)
    np.testing.assert_allclose(rows[:, :2 * n] @ t_zone, defl.deflection(upper, lower),
                               rtol=1e-9, atol=1e-15)
    upper[0] += 5.0  # an end cell 5 K off its neighbour
    lower[-1] -= 2.0  # and the other end's lower cell 2 K below its neighbour
    np.testing.assert_allclose(rows[:, :2 * n] @ t_zone + 5.0 * rows[:, 2 * n]
                               + 2.0 * rows[:, 2 * n + 1], defl.deflection(upper, lower),
                               rtol=1e-9, atol=1e-15)
    assert all(m[j] - m[n + j] > 0 for j in range(n))  # a hotter upper half hogs


def test_the_allocation_map_descends_the_weighted_squared_errors():
    """Oracle: the deflection model differentiated numerically. ``-A_j t`` is minus the
    half-gradient in station ``j``'s differential of ``y_mid^2 + w sum_s y_s^2``
    (each station's deflection from the model itself, not the map), and ``q_j`` that
    sum's curvature; with ``w = 0`` the rows are the mid-span loop's ``l_j m``."""
    n = 10
    defl = DeflectionModel(ShellParameters())
    rng = np.random.default_rng(5)
    t_zone = 600.0 + 5.0 * rng.standard_normal(2 * n)

    def cost(t, w):
        y = defl.deflection(*defl.nodes_from_zones(t, n))
        return 0.5 * (y[-1] ** 2 + w * (y[:-1] ** 2).sum())

    for w in (0.0, 0.15, 2.0):
        cp = controller_preset(allocation_station_weight=w)
        amap = np.array(cp.allocation_map)
        descent, squares = amap[:n * (2 * n + 2)].reshape(n, 2 * n + 2), amap[-n:]
        for j in (0, 4, 9):
            step = np.zeros(2 * n)
            # half a kelvin of correction c_j (upper +c, lower -c): central differences
            step[j], step[n + j] = 0.5, -0.5
            gradient = (cost(t_zone + step, w) - cost(t_zone - step, w)) / 1.0
            curvature = (cost(t_zone + step, w) - 2 * cost(t_zone, w)
                         + cost(t_zone - step, w)) / 0.25
            assert -(descent[j, :2 * n] @ t_zone) == pytest.approx(-gradient, rel=1e-6)
            assert squares[j] == pytest.approx(curvature, rel=1e-4)
    cp = controller_preset(allocation_station_weight=0.0)
    m = np.array(cp.midspan_map)
    amap = np.array(cp.allocation_map)
    lever = m[:n] - m[n:2 * n]
    np.testing.assert_allclose(amap[:n * (2 * n + 2)].reshape(n, -1), np.outer(lever, m),
                               rtol=1e-12)
    np.testing.assert_allclose(amap[-n:], lever ** 2, rtol=1e-12)


def _bound(conditions, window_h=12.0, **kw):
    params, profile = preset()
    return schedule_bound(params, conditions, profile, window_s=window_h * HOUR, **kw)


def test_block_system_is_the_plant_stepped_step_by_step():
    """Oracle: the plant's own exact step, applied L times with the heaters of a random
    schedule, against the block system's one product."""
    params, profile = preset()
    cond = PlantConditions(n_zones=20, heater_failed=(False,) * 3 + (True,) + (False,) * 16,
                           heater_stuck_on=(False,) * 7 + (True,) + (False,) * 12)
    model = ThermalModel(params, cond)
    nt = model.layout.n_temperatures
    phi_l, gamma_l, c_l, switchable = block_system(model, 60.0, 7)
    assert 3 not in switchable and 7 not in switchable and switchable.size == 18
    rng = np.random.default_rng(1)
    u = rng.random((7, switchable.size)) < 0.4
    x = model.initial_state(profile)[:, 0]
    x_block = phi_l @ x[:nt] + np.einsum("tiz,iz->t", gamma_l, u) + c_l
    for i in range(7):
        command = np.zeros(20, bool)
        command[switchable] = u[i]
        x = model.step(x, model.effective_heaters(command)[:, 0], 60.0)
    np.testing.assert_allclose(x_block, x[:nt], rtol=0, atol=1e-9)


def test_without_a_switchable_heater_the_bound_is_the_free_cooldown():
    """Oracle: every heater failed leaves one schedule; the bound is the uncontrolled
    cooldown's mid-span peak-to-peak at the block ends (the plant's own steps)."""
    params, profile = preset()
    cond = PlantConditions(n_zones=20, heater_failed=(True,) * 20)
    bound = _bound(cond, block_steps=30)
    _, trajectory = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                             duration_s=12 * HOUR, record_every=30)
    mid = trajectory.deflection_m[:, -1, 0]
    assert bound.bound_m == pytest.approx(mid.max() - mid.min(), rel=1e-6)
    np.testing.assert_allclose(bound.midspan_m, mid, rtol=0, atol=1e-9)


def test_a_station_cap_is_kept_or_refused():
    """With every heater failed there is one schedule, the free cooldown: a cap below
    its largest station deflection at the block ends leaves none (refused, naming the
    cap), one above it changes nothing. With heaters, the capped programme's duties
    through the plant's own steps keep every station within the cap at the block ends."""
    params, profile = preset()
    rows = station_rows(params)
    cond = PlantConditions(n_zones=20, heater_failed=(True,) * 20)
    _, trajectory = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                             duration_s=12 * HOUR, record_every=30)
    largest = np.abs(trajectory.deflection_m[1:, :, 0]).max()
    with pytest.raises(NoSchedule, match="station_cap_m"):
        _bound(cond, block_steps=30, station_cap_m=0.5 * largest)
    assert _bound(cond, block_steps=30, station_cap_m=2 * largest).bound_m == pytest.approx(
        _bound(cond, block_steps=30).bound_m, rel=1e-6)
    failed = tuple(z in (14, 15, 16, 17) for z in range(1, 21))
    cond = PlantConditions(n_zones=20, heater_failed=failed)
    free = _bound(cond, window_h=6.0, block_steps=30)
    model = ThermalModel(params, cond)
    cap = 0.02 * uncontrolled_peak_m(params, profile)
    capped = _bound(cond, window_h=6.0, block_steps=30, station_cap_m=cap)
    assert capped.bound_m >= free.bound_m - 1e-9  # a constraint more: never lower
    x = model.initial_state(profile)[:, 0]
    for k in range(capped.duty.shape[1]):
        x = model.step(x, np.nan_to_num(capped.duty[:, k]), 60.0)
        if (k + 1) % 30 == 0:
            assert np.abs(rows @ x[:rows.shape[1]]).max() <= cap * (1 + 1e-3)


@pytest.mark.slow
def test_the_bound_lies_below_every_controller():
    """The bound is below what the controllers achieve on the same plant and window
    (the uncontrolled cooldown, the paper's and the robust controller), for four
    adjacent failed lower heaters; its duties reproduce its mid-span through the plant."""
    params, profile = preset()
    params = replace(params, isolation_contactors=True)
    failed = tuple(z in (14, 15, 16, 17) for z in range(1, 21))
    cond = PlantConditions(n_zones=20, heater_failed=failed)
    bound = schedule_bound(params, cond, profile, window_s=24 * HOUR, block_steps=30)
    peak = uncontrolled_peak_m(params, profile)
    for cp in (ControllerParameters(mode=MODE_OFF), controller_preset("paper", params),
               controller_preset("robust", params)):
        _, tr = simulate(params, profile, cp, cond, duration_s=24 * HOUR, record_every=30)
        mid = tr.deflection_m[:, -1, 0]
        assert bound.bound_m <= mid.max() - mid.min()
    assert bound.bound_m < 0.01 * peak  # no floor: the block ends can be held flat
    # its duties as on/off relays are one schedule: never below the bound
    assert bound.relay_schedule_m >= bound.bound_m
    # the duties through the plant (their mean over each step) give the bound's mid-span
    model = ThermalModel(params, cond)
    x = model.initial_state(profile)[:, 0]
    row = midspan_row(params)
    y = [row @ x[:row.size]]
    for k in range(bound.duty.shape[1]):
        duty = np.nan_to_num(bound.duty[:, k])
        x = model.step(x, duty, 60.0)
        if (k + 1) % 30 == 0:
            y.append(row @ x[:row.size])
    np.testing.assert_allclose(y, bound.midspan_m, rtol=0, atol=1e-3 * peak)


@pytest.mark.slow
def test_the_midspan_loop_takes_up_adjacent_failed_heaters():
    """Four adjacent failed lower heaters (14-17) on the nominal plant: with the outer
    loop on the mid-span alone once they are flagged, the mid-span peak-to-peak falls well
    below the station-by-station loop's (measured 12.9 % against 21.6 % over 60 h),
    while the stations away from the mid-span bow several-fold (146.9 % against 39.9 %
    of the uncontrolled peak: why the design study keeps the station loop)."""
    params, profile = preset()
    params = replace(params, isolation_contactors=True)
    failed = tuple(z in (14, 15, 16, 17) for z in range(1, 21))
    cond = PlantConditions(n_zones=20, heater_failed=failed)
    robust = controller_preset("robust", params)
    peak = uncontrolled_peak_m(params, profile)
    out = {}
    for name, cp in (("midspan", replace(robust, **MIDSPAN_LOOP)),
                     ("stations", replace(robust, allocation_rate_per_s=0.0))):
        summary, _ = simulate(params, profile, cp, cond, duration_s=60 * HOUR)
        out[name] = (float(summary.peak_to_peak(peak)[0]), float(summary.abs_max_m[0]))
    assert out["midspan"][0] < 0.8 * out["stations"][0]
    assert out["midspan"][1] > out["stations"][1]


@pytest.mark.slow
def test_the_shipped_station_loop_against_the_weighted_loop_on_adjacent_failures():
    """The same four failed heaters over 300 h, nominal plant. The shipped design is the
    station loop alone (the design study admits no loop under lost authority beside it:
    docs/controller-design.md): measured 21.6 % at the mid-span, within the paper's 22 %,
    with the largest station deflection 42.5 % of the uncontrolled peak. The loop that
    weighs the stations in (0.1, from two zones out, the previous design's) on the
    same station loop holds the mid-span no better (22.7 %) and bows the stations
    more (56.1 %)."""
    params, profile = preset()
    params = replace(params, isolation_contactors=True)
    failed = tuple(z in (14, 15, 16, 17) for z in range(1, 21))
    cond = PlantConditions(n_zones=20, heater_failed=failed)
    robust = controller_preset("robust", params)
    assert robust.allocation_rate_per_s == 0.0
    weighted = replace(robust, allocation_rate_per_s=40.0 / 3600.0, allocation_proportional=4.0,
                       allocation_station_weight=0.1, allocation_min_zones_out=2,
                       allocation_prediction_gain=1.5)
    peak = uncontrolled_peak_m(params, profile)
    out = {}
    for name, cp in (("stations", robust), ("weighted", weighted)):
        summary, _ = simulate(params, profile, cp, cond)
        out[name] = (float(summary.peak_to_peak(peak)[0]), float(summary.abs_max_m[0]))
    assert out["stations"][0] <= 0.22
    assert out["stations"][1] < 0.5 * peak
    assert out["weighted"][1] > out["stations"][1]


def test_limits_cli_rejects_bad_arguments(capsys):
    from orchestration.analysis import limits

    with pytest.raises(SystemExit) as exit_info:
        limits.main(["--window-h", "0.5"])
    assert exit_info.value.code == limits.EXIT_USAGE
    assert "--window-h 0.5 is outside 1..300" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        limits.main(["--block-steps", "0"])
    assert "--block-steps 0 is outside 1..600" in capsys.readouterr().err


def test_limits_report_marks_a_station_cap_no_schedule_meets(tmp_path):
    """A capped bound the programme refuses (``NoSchedule``) is reported as such, not as
    a number, and the page does not claim the heaters impose no floor."""
    import math

    from orchestration.analysis import limits

    entry = {"case": "4 failed", "faults": "failed:14,15,16,17", "draw": 1,
             "paper_pct": 22.0, "bound_pct": 0.0, "hottest_blanket_C": 800.0,
             "paper_window_pct": 200.0, "paper_pct_300h": 491.4,
             "robust_window_pct": 16.0, "robust_pct_300h": 21.6,
             "robust_station_pct": 42.5, "capped_bound_pct": math.inf,
             "capped_relay_schedule_pct": math.inf, "solve_s": 1.0}
    md, _ = limits.write([entry], tmp_path, "cmd", 24.0, 30)
    text = md.read_text()
    assert "| 0.00 | no schedule | 42.5 |" in text
    assert "no duty schedule meets the cap" in text
    assert "impose no floor on these rows" not in text
    finite = dict(entry, capped_bound_pct=0.52, capped_relay_schedule_pct=48.1)
    md, _ = limits.write([finite], tmp_path, "cmd", 24.0, 30)
    assert "0.52 % with the stations capped: the heaters impose no floor" in md.read_text()
