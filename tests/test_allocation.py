"""The outer loop on the mid-span under lost authority (``allocation_rate_per_s``) and the
lower bound of any controller on a plant's mid-span peak-to-peak (``core.limits``)."""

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
from turbineshell.core.controller.parameters import MODE_OFF
from turbineshell.core.limits import block_system, midspan_row, schedule_bound
from turbineshell.core.thermal import ThermalModel

HOUR = 3600.0
#: The mid-span loop under lost authority as the design study tried it (the robust
#: preset leaves it off: docs/controller.md).
MIDSPAN_LOOP = dict(allocation_rate_per_s=20.0 / 3600.0, allocation_proportional=4.0)


def test_the_shares_move_the_midspan_by_the_gain_times_the_error():
    """Oracle: the least-norm solution of ``sum l_k c_k = g e``; the shares are
    proportional to the leverage and move the mid-span estimate by exactly ``g e``."""
    leverage = np.array([4.2e-6, 8.4e-6, 12.7e-6, 8.9e-6])
    squares = float(leverage @ leverage)
    shares = np.array([rules.allocation_share(-2e-5, lev, squares, 4.0) for lev in leverage])
    assert leverage @ shares == pytest.approx(4.0 * -2e-5)
    lstsq = np.linalg.lstsq(leverage[None, :], [4.0 * -2e-5], rcond=None)[0]
    np.testing.assert_allclose(shares, lstsq)


def test_a_latched_fault_hands_the_outer_loop_to_the_midspan():
    """Zone 15 fails open under a hogging estimate: before the latch each station's
    correction is its own (``K e + i``); after it, ``c - i`` is proportional to each
    station's leverage on the mid-span (zero at the stations that cannot move), and
    moves the mid-span estimate by the gain times its error (the thermocouple check
    off, the blankets at their zones' temperatures: the committed are the readings)."""
    cp = controller_preset(sensor_check=False, **MIDSPAN_LOOP)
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


def test_the_midspan_map_is_the_deflection_models():
    """The controller's mid-span map against the deflection model itself: zone readings
    with the end cells equal to their neighbours, plus the end cells' own columns."""
    cp = controller_preset()
    n = cp.n_zones_per_half
    m = np.array(cp.midspan_map)
    rng = np.random.default_rng(3)
    t_zone = 600.0 + 20.0 * rng.standard_normal(2 * n)
    defl = DeflectionModel(ShellParameters())
    upper, lower = defl.nodes_from_zones(t_zone, n)
    assert m[:2 * n] @ t_zone == pytest.approx(defl.deflection(upper, lower)[-1])
    upper[0] += 5.0  # an end cell 5 K off its neighbour
    assert m[:2 * n] @ t_zone + 5.0 * m[2 * n] == pytest.approx(
        defl.deflection(upper, lower)[-1])
    assert all(m[j] - m[n + j] > 0 for j in range(n))  # a hotter upper half hogs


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
    loop on the mid-span once they are flagged, the mid-span peak-to-peak falls well
    below the station-by-station loop's (measured 15.0 % against 25.7 % over 300 h;
    here 60 h), while the stations away from the mid-span bow more (the reason the
    robust preset leaves it off)."""
    params, profile = preset()
    params = replace(params, isolation_contactors=True)
    failed = tuple(z in (14, 15, 16, 17) for z in range(1, 21))
    cond = PlantConditions(n_zones=20, heater_failed=failed)
    peak = uncontrolled_peak_m(params, profile)
    robust = controller_preset("robust", params)
    assert robust.allocation_rate_per_s == 0.0
    out = {}
    for name, cp in (("midspan", replace(robust, **MIDSPAN_LOOP)), ("stations", robust)):
        summary, _ = simulate(params, profile, cp, cond, duration_s=60 * HOUR)
        out[name] = (float(summary.peak_to_peak(peak)[0]), float(summary.abs_max_m[0]))
    assert out["midspan"][0] < 0.8 * out["stations"][0]
    assert out["midspan"][1] > out["stations"][1]


def test_limits_cli_rejects_bad_arguments(capsys):
    from orchestration.analysis import limits

    with pytest.raises(SystemExit) as exit_info:
        limits.main(["--window-h", "0.5"])
    assert exit_info.value.code == limits.EXIT_USAGE
    assert "--window-h 0.5 is outside 1..300" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        limits.main(["--block-steps", "0"])
    assert "--block-steps 0 is outside 1..600" in capsys.readouterr().err
