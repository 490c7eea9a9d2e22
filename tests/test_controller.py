"""The cascaded controller and the in-process closed loop (core)."""

from __future__ import annotations

import numpy as np
import pytest

from turbineshell.core import PlantConditions, preset, rules
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import (
    BLANKET_LIMIT_OFF_K,
    MODE_FULL,
    MODE_INNER,
    MODE_OFF,
    CascadedController,
    ControllerParameters,
    controller_preset,
    relay_update,
    zone_references,
)


def test_relay_has_hysteresis_band():
    """On below ref - band/2, off above ref + band/2, unchanged inside the band."""
    refs = np.full(5, 500.0)
    temps = np.array([498.9, 499.5, 500.0, 500.5, 501.1])
    assert relay_update(np.zeros(5, bool), temps, refs, 2.0).tolist() == [
        True, False, False, False, False]
    assert relay_update(np.ones(5, bool), temps, refs, 2.0).tolist() == [
        True, True, True, True, False]


def test_hold_profile_follows_natural_profile_with_minimum_at_hold_temperature():
    """hold_j - T_amb is proportional to nat_j - T_amb and its minimum is T_hold."""
    cp = ControllerParameters()
    hold, nat = cp.hold_profile_K, np.asarray(cp.natural_profile_K)
    assert hold.min() == pytest.approx(cp.hold_min_K)
    ratio = (hold - cp.ambient_K) / (nat - cp.ambient_K)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
    assert np.argmax(hold) == np.argmax(nat)


def test_outer_loop_signs_hogging_lowers_upper_and_raises_lower_references():
    """y > 0 (upper hotter): upper references drop by K y, lower rise by K y."""
    cp = ControllerParameters()
    cooled = np.full((10, 1), 790.0)  # above the hold profile: base = 900 K everywhere
    y = np.zeros((10, 1))
    y[4] = 1e-4  # 0.1 mm upward at station 5
    refs = zone_references(cp, cooled, y)[:, 0]
    assert refs[4] == pytest.approx(790.0 - 50.0 * 0.1)   # K = 50 K/mm
    assert refs[14] == pytest.approx(790.0 + 50.0 * 0.1)
    others = np.delete(refs, [4, 14])
    np.testing.assert_allclose(others, 790.0)


def test_fully_populated_gain_matrix_spreads_the_correction():
    """Off-diagonal K entries move references at other stations."""
    gain = np.eye(10) * 5e4
    gain[0, 4] = 2e4
    cp = ControllerParameters(gain_K_per_m=tuple(gain.ravel()))
    y = np.zeros((10, 1))
    y[4] = 1e-4
    refs = zone_references(cp, np.full((10, 1), 790.0), y)[:, 0]
    assert refs[0] == pytest.approx(790.0 - 2.0) and refs[10] == pytest.approx(792.0)


def test_inner_mode_uses_fixed_offset_and_ignores_deflection():
    cp = ControllerParameters(mode=MODE_INNER, inner_offset_K=-4.0)
    refs = zone_references(cp, np.full((10, 1), 790.0), np.full((10, 1), 1e-3))[:, 0]
    np.testing.assert_allclose(refs[:10], 788.0)
    np.testing.assert_allclose(refs[10:], 792.0)


def test_references_are_clipped_to_limits():
    cp = ControllerParameters()
    refs = zone_references(cp, np.full((10, 1), 800.0), np.full((10, 1), -1e-2))
    assert refs.max() == cp.reference_max_K


def test_base_reference_is_a_running_minimum_so_heating_cannot_ratchet_it():
    """Once a zone has cooled to T, reheating it does not raise its own base reference."""
    ctrl = CascadedController(ControllerParameters(mode=MODE_INNER), 1)
    temps = np.full((20, 1), 790.0)
    ctrl.execute(temps, np.zeros((10, 1)))
    hot = temps + 30.0
    ctrl.execute(hot, np.zeros((10, 1)))
    assert (ctrl.references <= 790.0 + 1e-9).all()
    assert not ctrl.heater_on.any()


def test_off_mode_never_heats():
    ctrl = CascadedController(ControllerParameters(mode=MODE_OFF), 3)
    cmd = ctrl.execute(np.full((20, 3), 300.0), np.zeros((10, 3)))
    assert not cmd.any()


def test_feedback_rules_need_two_samples_of_the_same_command():
    """Failed: on at both samples and no power; stuck: off at both and power. A relay
    that has just switched is not a fault (a master may deliver it one step late)."""
    held = np.array([True, True, False, False, True, False])
    before = np.array([True, True, False, False, False, True])
    drawing = np.array([True, False, True, False, False, True])
    assert rules.feedback_failed(held, before, drawing).tolist() == [
        False, True, False, False, False, False]
    assert rules.feedback_stuck(held, before, drawing).tolist() == [
        False, False, True, False, False, False]
    # the same functions on scalars (what the compiled kernel calls)
    assert rules.feedback_failed(True, True, False) and not rules.feedback_stuck(True, True,
                                                                                  True)


def test_effective_heater_rule_truth_table():
    """Energised = (command and working, or stuck closed) and the contactor closed."""
    cases = [(c, w, s, i) for c in (False, True) for w in (False, True) for s in (False, True)
             for i in (False, True)]
    for c, w, s, i in cases:
        assert bool(rules.effective_heater(c, w, s, i)) == (((c and w) or s) and not i)


def test_reference_pair_hands_a_flagged_zones_share_to_its_partner():
    up, lo = rules.reference_pair(700.0, 5.0, False, False, 600.0, 800.0)
    assert (up, lo) == (705.0, 695.0)
    up, lo = rules.reference_pair(700.0, 5.0, False, True, 600.0, 800.0)  # lower flagged
    assert up == 710.0  # the upper zone carries the whole differential 2 c
    up, lo = rules.reference_pair(700.0, -150.0, True, False, 600.0, 800.0)
    assert lo == 800.0  # clipped at the reference limit


def test_integral_stops_where_the_station_has_no_authority():
    """Anti-windup: a positive step needs can_raise, a negative one can_lower."""
    assert rules.integral_update(1.0, 0.01, 60.0, True, False, 100.0) == pytest.approx(1.6)
    assert rules.integral_update(1.0, 0.01, 60.0, False, True, 100.0) == 1.0
    assert rules.integral_update(1.0, -0.01, 60.0, False, True, 100.0) == pytest.approx(0.4)
    assert rules.integral_update(99.9, 0.01, 60.0, True, True, 100.0) == 100.0
    # an upper zone free-cooling above its band cannot be cooled more; the lower can heat
    assert rules.can_raise_differential(650.0, 600.0, 640.0, False, False, 818.0, 0.5)
    assert not rules.can_raise_differential(818.0, 650.0, 640.0, False, False, 818.0, 0.5)
    assert not rules.can_raise_differential(650.0, 600.0, 640.0, True, True, 818.0, 0.5)


def test_robust_controller_latches_a_failed_heater_and_hands_over_its_station():
    """Zone 15 commanded on for two samples draws nothing: latched failed at the second
    sample (detection time recorded), commanded off for good, and upper zone 5 then
    carries the station's whole correction; no other zone is flagged. (The thermocouple
    check off: these held synthetic readings contradict its observer; test_sensors.py.
    The blankets at their zones' temperatures hold no heat the correction counts. The
    station-by-station loop throughout: test_allocation.py has the mid-span loop that
    takes over a latched fault. The cutout off: its fail-safe would read these held
    blankets, which do not rise when heated, as failed thermocouples.)"""
    cp = controller_preset(sensor_check=False, allocation_rate_per_s=0.0,
                           blanket_limit_K=BLANKET_LIMIT_OFF_K)
    ctrl = CascadedController(cp)
    t = np.full((20, 1), 600.0)
    t[14] = 540.0  # zone 15 cold: its relay closes
    blanket = t.copy()
    y = np.full((10, 1), 2e-5)  # hog: upper references down, lower up
    drawing = np.zeros((20, 1), bool)
    for time_s in (0.0, 60.0, 120.0):
        integral = ctrl.integral_K.copy()  # what this sample's references use
        cmd = ctrl.execute(t, y, drawing=drawing, t_blanket_K=blanket, time_s=time_s)
        drawing = cmd.copy()
        drawing[14] = False  # heater 15 failed open
    assert ctrl.fault_kind[:, 0].tolist() == [0] * 14 + [1] + [0] * 5
    assert ctrl.detection_time_s[14, 0] == 120.0 and not cmd[14, 0]
    base, c = ctrl.base[4, 0], (cp.gain_matrix @ (-y))[4, 0] + integral[4, 0]
    assert ctrl.references[4, 0] == pytest.approx(max(base + 2 * c, cp.reference_min_K))


def test_robust_controller_isolates_a_stuck_relay_and_cuts_out_a_hot_blanket():
    """A welded relay is latched stuck closed and isolated; a blanket at its cutout holds
    its heater off (the thermocouple check off, as above). A heated blanket rises
    (83 K in a sample, the cutout's fail-safe expects it), the others stay at their
    zones' temperatures."""
    cp = controller_preset(sensor_check=False)
    ctrl = CascadedController(cp)
    t = np.full((20, 1), 700.0)  # hot: every relay off
    blanket = np.full((20, 1), 700.0)
    drawing = np.zeros((20, 1), bool)
    drawing[6] = True  # relay 7 welded
    for time_s in (0.0, 60.0, 120.0):
        cmd = ctrl.execute(t, np.zeros((10, 1)), drawing=drawing, t_blanket_K=blanket,
                           time_s=time_s)
        drawing = cmd.copy()
        drawing[6] = not ctrl.isolate[6, 0]  # welded, until its contactor opens
        blanket = np.where(drawing, t + 83.0, t)
    assert (ctrl.fault_kind[:, 0] != 2).sum() == 19 and not (ctrl.fault_kind == 3).any()
    assert ctrl.fault_kind[6, 0] == 2 and ctrl.isolate[:, 0].tolist() == [False] * 6 + [
        True] + [False] * 13
    assert ctrl.detection_time_s[6, 0] == 0.0  # off since the start, drawing at the first
    cold = np.full((20, 1), 500.0)  # every zone calls for heat ...
    blanket[2] = cp.blanket_limit_K  # ... but blanket 3 is at its cutout
    cmd = ctrl.execute(cold, np.zeros((10, 1)), drawing=drawing, t_blanket_K=blanket,
                       time_s=180.0)
    assert not cmd[2, 0] and not cmd[6, 0] and cmd[np.r_[0:2, 3:6, 7:20], 0].all()


def test_controller_parameters_reject_bad_values_naming_them():
    with pytest.raises(ValueError, match=r"hold_min_K = 250.0 is outside the allowed range"):
        ControllerParameters(hold_min_K=250.0)
    with pytest.raises(ValueError, match=r"gain_K_per_m has 4 entries: exactly 100"):
        ControllerParameters(gain_K_per_m=(1.0, 2.0, 3.0, 4.0))
    with pytest.raises(ValueError, match=r"mode = 3 is outside the allowed range \[0, 2\]"):
        ControllerParameters(mode=3)


def test_closed_loop_batch_equals_runs_one_by_one():
    """A batch of differently faulted runs equals each run simulated alone."""
    p, profile = preset()
    conds = [PlantConditions(),
             PlantConditions().with_zone("heater_failed", 15, True),
             PlantConditions(loss_lower_factor=3.0),
             PlantConditions().with_zone("contact_resistance_factor", 4, 20.0)]
    override = np.full((20, 4), -1)
    override[6, 1] = 1
    kwargs = dict(duration_s=20 * 3600.0, dt_s=60.0)
    cp = ControllerParameters(mode=MODE_FULL)
    batch, _ = simulate(p, profile, cp, conds, input_override=override, **kwargs)
    for r, cond in enumerate(conds):
        alone, _ = simulate(p, profile, cp, cond, input_override=override[:, [r]], **kwargs)
        np.testing.assert_array_equal(batch.relay_operations[:, r], alone.relay_operations[:, 0])
        # the batch steps group by group, a lone run by one fused product: the sums
        # run in another order, so agreement is to rounding (1e-15 m, 1e-9 K)
        for name in ("mid_max_m", "mid_min_m", "abs_max_m"):
            np.testing.assert_allclose(getattr(batch, name)[r], getattr(alone, name)[0],
                                       rtol=0, atol=1e-15)
        assert batch.blanket_max_K[r] == pytest.approx(alone.blanket_max_K[0], abs=1e-9)
        assert batch.heater_energy_J[r] == pytest.approx(alone.heater_energy_J[0], rel=1e-12)


@pytest.mark.slow
def test_controlled_cooldown_reduces_deflection_and_holds():
    """Nominal full control: hog far below the uncontrolled peak; the shell is held warm."""
    p, profile = preset()
    off, _ = simulate(p, profile, ControllerParameters(mode=MODE_OFF))
    on, traj = simulate(p, profile, ControllerParameters(), record_every=600)
    peak = off.abs_max_m[0]
    assert on.mid_max_m[0] < 0.2 * peak          # the reverse-U is suppressed
    assert on.peak_to_peak(peak)[0] < 0.5 * off.peak_to_peak(peak)[0]
    final = traj.shell_K[-1, :, 0]
    assert final.min() > ControllerParameters().hold_min_K - 5.0


def test_lowering_the_hold_mid_run_lowers_the_base_to_the_running_minimum():
    """The hold profile is tunable: after it drops, the base reference is the lowest
    cooler-zone reading so far again, not the old hold profile."""
    from dataclasses import replace

    cp = ControllerParameters(mode=MODE_INNER)
    ctrl = CascadedController(cp, 1)
    temps = np.full((20, 1), 650.0)
    ctrl.execute(temps)
    assert ctrl.references.max() == pytest.approx(cp.hold_profile_K.max())  # hold above 650
    ctrl.cp = replace(cp, hold_min_K=450.0)
    assert ctrl.cp.hold_profile_K.max() < 650.0
    ctrl.execute(temps + 20.0)  # warmer now: the running minimum stays 650 K
    np.testing.assert_array_equal(ctrl.references, 650.0)
