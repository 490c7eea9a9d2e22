"""The committed temperature (the heat held in the blankets and a pulse still to come)
and the command latency the controller learns from the power feedback."""

from __future__ import annotations

import numpy as np
import pytest

from turbineshell.core import HotShutdownProfile, ShellParameters, ThermalModel, rules
from turbineshell.core.controller import (
    BLANKET_LIMIT_OFF_K,
    CascadedController,
    controller_preset,
)
from turbineshell.core.deflection import DeflectionModel

# The controllers here read held synthetic blankets, which do not rise when heated: the
# cutout is off (its fail-safe would read them as failed thermocouples, FAULT_BLANKET).
HELD = dict(sensor_check=False, blanket_limit_K=BLANKET_LIMIT_OFF_K)


def test_committed_temperature_counts_the_blanket_heat_within_its_bound():
    share, limit, pulse, decay = 0.01, 170.0, 1.2, 0.5

    def committed(t, tb, gain, ahead=False, pending=False):
        return rules.committed_temperature(t, tb, share, limit, gain, ahead, pending, pulse,
                                           decay)

    assert committed(600.0, 700.0, 1.0) == pytest.approx(601.0)
    assert committed(600.0, 700.0, 2.5) == pytest.approx(602.5)
    assert committed(600.0, 700.0, 0.0) == 600.0
    # a blanket cooler than its element draws heat from it
    assert committed(600.0, 550.0, 1.0) == pytest.approx(599.5)
    # beyond the healthy rise (an air gap, a failed thermocouple): the bound counts
    assert committed(600.0, 1100.0, 1.0) == pytest.approx(601.7)
    assert committed(600.0, 0.0, 1.0) == pytest.approx(598.3)
    # one sample ahead, gain 1: the pair's energy, plus the pulse acting over the sample
    assert committed(600.0, 700.0, 1.0, True, False) == pytest.approx(601.0)
    assert committed(600.0, 700.0, 1.0, True, True) == pytest.approx(602.2)
    # gain 0: the element one sample on; half the rise passed on, or the heater on
    assert committed(600.0, 700.0, 0.0, True, False) == pytest.approx(600.5)
    assert committed(600.0, 700.0, 0.0, True, True) == pytest.approx(600.5 + 1.2 - 0.85)


def test_the_latency_vote_reads_which_command_the_feedback_followed():
    held = np.array([True, True, False, False, True])
    before = np.array([False, False, True, True, True])
    drawing = np.array([True, False, False, True, False])
    # followed the last command (+1), the one before (-1); equal commands tell nothing
    np.testing.assert_array_equal(rules.latency_vote(held, before, drawing), [1, -1, 1, -1, 0])
    assert rules.latency_vote(True, False, True) == 1  # scalars, as the sample calls it


def test_the_controllers_model_of_the_blanket_heat_is_the_plants():
    """Shares, pulse and bound from the nominal plant: C_b / C_e, P T / C_e, P / G_c."""
    cp = controller_preset()
    (share_u, share_l), limit, (pulse_u, pulse_l), decay = cp.blanket_heat
    p = ShellParameters()
    element_u = p.mass_per_length_upper_kg_per_m * p.specific_heat_J_per_kg_K \
        * p.element_length_m
    element_l = p.mass_per_length_lower_kg_per_m * p.specific_heat_J_per_kg_K \
        * p.element_length_m
    assert share_u == pytest.approx(18.0e3 / element_u) and share_l == pytest.approx(
        18.0e3 / element_l)
    assert pulse_u == pytest.approx(34.0e3 * 60.0 / element_u)
    assert pulse_l == pytest.approx(34.0e3 * 60.0 / element_l)
    assert limit == pytest.approx(34.0e3 / 200.0)
    assert decay == pytest.approx(np.exp(-60.0 * 200.0 / 18.0e3))


def _pulse(zone):
    """The plant after one 60 s pulse into ``zone`` from the hot shutdown, the same
    cooldown without it, and what the controller knows of the blanket heat."""
    p = ShellParameters()
    model = ThermalModel(p)
    lay = model.layout
    x0 = model.initial_state(HotShutdownProfile())[:, 0]
    z = zone - 1
    on = np.zeros(lay.n_zones)
    on[z] = 1.0
    shares, limit, pulses, decay = controller_preset().blanket_heat
    heat = (shares[int(z >= 10)], limit, pulses[int(z >= 10)], decay)
    return (p, model, lay, z, on, model.step(x0, on, 60.0),
            model.step(x0, np.zeros(lay.n_zones), 60.0), heat)


@pytest.mark.parametrize("zone", [1, 5, 15, 20])
def test_a_pulses_committed_temperature_is_its_energy_in_the_element(zone):
    """Oracle: the plant's energy balance. One 60 s pulse into zone ``zone`` from the hot
    shutdown (the plant counts P T = 2.04 MJ of heater energy); right after it the
    committed temperature (gain 1) of the zone, relative to the same cooldown without the
    pulse, is that energy over the element's heat capacity, less what left the
    blanket-element pair during the pulse (measured 1.0-1.7 %: within 2 %). Fifteen
    minutes later (ten blanket time constants) the element itself has reached it, less
    what it has passed along the shell meanwhile (measured 6-7 %: within 8 %), while
    the reading alone right after the pulse shows not half of it."""
    p, model, lay, z, _, pulsed, free, (share, limit, pulse, decay) = _pulse(zone)
    energy_J = (pulsed - free)[lay.heater_energy]  # one accumulator for all heaters
    assert energy_J == pytest.approx(p.heater_power_W * 60.0)
    element, blanket = lay.zone_nodes[z], lay.blankets.start + z
    committed = [rules.committed_temperature(x[element], x[blanket], share, limit, 1.0,
                                             False, False, pulse, decay)
                 for x in (pulsed, free)]
    rise = committed[0] - committed[1]
    assert pulse * 0.98 <= rise <= pulse  # P T / C_e, less what left the pair
    assert pulsed[element] - free[element] < 0.5 * rise
    off = np.zeros(lay.n_zones)
    for _ in range(15):
        pulsed, free = model.step(pulsed, off, 60.0), model.step(free, off, 60.0)
    assert rise * 0.92 <= pulsed[element] - free[element] <= rise


@pytest.mark.parametrize("zone", [5, 15])
@pytest.mark.parametrize("heated", [False, True])
def test_one_sample_ahead_is_where_the_plant_takes_the_element(zone, heated):
    """Oracle: the plant one step on. After a pulse, the element's temperature one sample
    later (gain 0, ``ahead``), heater on or off over that sample, against the plant's,
    both relative to the cooldown without any pulse: within 3 % of the rise (measured
    0.8-1.3 %; the pair's model leaves out the losses and the conduction along the
    shell)."""
    _, model, lay, z, on, pulsed, free, (share, limit, pulse, decay) = _pulse(zone)
    element, blanket = lay.zone_nodes[z], lay.blankets.start + z
    predicted = [rules.committed_temperature(x[element], x[blanket], share, limit, 0.0, True,
                                             h, pulse, decay)
                 for x, h in ((pulsed, heated), (free, False))]
    after = model.step(pulsed, on if heated else np.zeros(lay.n_zones), 60.0)
    baseline = model.step(free, np.zeros(lay.n_zones), 60.0)
    reached = after[element] - baseline[element]
    assert predicted[0] - predicted[1] == pytest.approx(reached, rel=0.03)


def _gauss_seidel_and_jacobi_feedback(latency: int, samples: int = 6):
    """Drive a controller whose zone 15 relay switches every sample, its power feedback
    following the command of the last sample (latency 0) or of the one before (1)."""
    ctrl = CascadedController(controller_preset(**HELD))
    t = np.full((20, 1), 600.0)
    commands = [np.zeros((20, 1), bool), np.zeros((20, 1), bool)]
    for k in range(samples):
        t[14] = 590.0 if k % 2 == 0 else 610.0  # cold, then warm: the relay toggles
        drawing = commands[-1 - latency].copy()
        commands.append(ctrl.execute(t, np.zeros((10, 1)), drawing=drawing, t_blanket_K=t,
                                     time_s=60.0 * k).copy())
    return ctrl


def test_the_controller_learns_a_one_step_latency_from_the_power_feedback():
    gauss_seidel, jacobi = (_gauss_seidel_and_jacobi_feedback(lat) for lat in (0, 1))
    assert gauss_seidel.latency_votes[0, 0] > 0 and jacobi.latency_votes[0, 0] < 0
    # no fault latched from the late feedback in either
    assert not gauss_seidel.fault_kind.any() and not jacobi.fault_kind.any()


def test_a_late_controller_counts_the_pulse_still_to_come():
    """Learned one step late, a relay held on acts on its reading plus one pulse: a zone
    just under its reference's band opens a sample earlier than without compensation."""
    def last_command(compensating):
        cp = controller_preset(**HELD, latency_compensation=compensating)
        ctrl = CascadedController(cp)
        ctrl.latency_votes[:] = -5  # learned: one step late
        ctrl.heater_on[14] = True  # zone 15 held on; its pulse of this step is still to come
        ctrl.heater_on_before[14] = True
        t = np.full((20, 1), 600.0)
        y = np.zeros((10, 1))
        ctrl.execute(t, y, drawing=ctrl.heater_on.copy(), t_blanket_K=t, time_s=0.0)
        ref = ctrl.references[14, 0]
        # a reading inside the band, less than one pulse below its top
        _, _, (_, pulse), _ = cp.blanket_heat
        t[14] = ref + 0.5 * cp.hysteresis_K - 0.5 * pulse
        ctrl.execute(t, y, drawing=ctrl.heater_on.copy(), t_blanket_K=t, time_s=60.0)
        return bool(ctrl.heater_on[14, 0])

    assert last_command(False) and not last_command(True)


def test_an_estimate_of_the_last_samples_readings_is_brought_to_this_ones():
    """A Jacobi master hands the controller the estimate of the step before: the
    compensating controller finds its basis and corrects as if it were current; the
    paper's takes it as it comes."""
    estimate = DeflectionModel(ShellParameters()).zone_estimate_map(10)
    before = np.full((20, 1), 600.0)
    now = before.copy()
    now[:10] += 3.0  # the upper half warmed: a hog since the estimate was made
    for compensating in (True, False):
        cp = controller_preset(**HELD, latency_compensation=compensating,
                               prediction_gain=0.0)
        late, current = CascadedController(cp), CascadedController(cp)
        for ctrl, second in ((late, estimate @ before), (current, estimate @ now)):
            ctrl.execute(before, estimate @ before, drawing=np.zeros((20, 1), bool),
                         t_blanket_K=before, time_s=0.0)
            ctrl.execute(now, second, drawing=np.zeros((20, 1), bool), t_blanket_K=now,
                         time_s=60.0)
        same = np.allclose(late.correction_K, current.correction_K, rtol=0, atol=1e-9)
        assert same == compensating


def test_end_cells_are_inferred_only_with_the_observers_disturbances():
    """The robust preset infers them; without the thermocouple check (or its disturbance
    states) there is nothing to infer from and the end cells stay equal to their
    neighbours, as in the paper's controller."""
    assert controller_preset().infers_end_cells
    assert not controller_preset(sensor_check=False).infers_end_cells
    assert not controller_preset(observer_disturbance_K=0.0).infers_end_cells
    assert not controller_preset("paper").infers_end_cells
