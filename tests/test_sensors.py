"""Thermocouple faults and the robust controller's thermocouple check.

Oracles: the fault rules by hand; the observer against the exact model it is built on
(zero residual) and against python-control's own Kalman gain; the loop against the
compiled kernel and the FMU co-simulation (the same decisions, bit for bit where the
decisions are booleans); the plant faults of the campaign (no false alarm).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from orchestration.case.baseline import uncontrolled_baseline
from turbineshell.core import PlantConditions, preset, rules, sample
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import (
    FAULT_BLANKET,
    FAULT_NONE,
    ROBUST_JUMP_THRESHOLDS_K,
    CascadedController,
    ControllerParameters,
    controller_preset,
)
from turbineshell.core.observer import kalman_gain, nominal_model, observer_design
from turbineshell.core.rules import thermocouple_reading
from turbineshell.core.sensors import (
    TC_OFFSET,
    TC_OPEN,
    TC_OPEN_READING_K,
    TC_STUCK,
    SensorFaults,
    SensorNoise,
    Thermocouples,
)
from turbineshell.faults import (
    FaultSpecError,
    SensorOverride,
    compile_schedule,
    format_fault,
    parse_fault,
    parse_faults,
    sensor_faults,
    to_core,
)
from turbineshell.fmu.interface import hot_shutdown_inputs
from turbineshell.scenarios import StudyRow, run_batch, scenario_key, variability

PARAMS, PROFILE = preset()


def _ppk(summary) -> np.ndarray:
    peak = uncontrolled_baseline(60.0, 300 * 3600.0).peak_m
    return 100.0 * (summary.mid_max_m - summary.mid_min_m) / peak


def _run(specs, hours=300.0, controller="robust", conditions=None):
    core = to_core(parse_faults(specs), 60.0)
    if conditions is not None:
        core["conditions"] = conditions
    summary, _ = simulate(PARAMS, PROFILE, controller_preset(controller),
                          duration_s=hours * 3600.0, **core)
    return summary


# --------------------------------------------------------------------------- the fault model

@pytest.mark.parametrize("spec, mode, bias, drift, onset", [
    ("tc_open:7", TC_OPEN, 0.0, 0.0, 0.0),
    ("tc_stuck:17@2h", TC_STUCK, 0.0, 0.0, 7200.0),
    ("tc_bias:3:-5@10min", TC_OFFSET, -5.0, 0.0, 600.0),
    ("tc_drift:20:0.5@1d", TC_OFFSET, 0.0, 0.5 / 3600.0, 86400.0),
])
def test_sensor_faults_parse_into_overrides_of_what_is_read(spec, mode, bias, drift, onset):
    fault = parse_fault(spec)
    (ov,) = fault.overrides()
    assert ov == SensorOverride(int(spec.split(":")[1].split("@")[0]), mode, bias, drift, onset)
    assert ov.variable == f"T_zone_{ov.zone}"
    plant = PlantConditions()
    assert fault.apply(plant) is plant  # the plant is not changed: what is read is
    assert parse_fault(format_fault(fault)).overrides() == fault.overrides()


@pytest.mark.parametrize("spec, message", [
    ("tc_bias:7", "tc_bias needs its value: tc_bias:Z:KELVIN"),
    ("tc_bias:7:600", r"outside the allowed range \[-500, 500\]"),
    ("tc_drift:7:-101", r"outside the allowed range \[-100, 100\]"),
    ("tc_open:7:3", "takes no factor"),
    ("tc_open:21", "outside 1..20"),
])
def test_bad_sensor_faults_name_the_value_and_list_the_forms(spec, message):
    with pytest.raises(FaultSpecError, match=message) as err:
        parse_faults([spec])
    assert "tc_drift:Z:K_PER_H" in str(err.value)  # the grammar comes with the error


def test_the_reading_rule_by_hand():
    true = np.array([700.0, 700.0, 700.0, 700.0, 700.0])
    mode = np.array([0, TC_OPEN, TC_STUCK, TC_OFFSET, TC_OFFSET])
    frozen = np.array([0.0, 0.0, 690.0, 0.0, 0.0])
    bias = np.array([0.0, 0.0, 0.0, 5.0, -2.0])
    drift = np.array([0.0, 0.0, 0.0, 0.0, 1.0 / 3600.0])
    after = thermocouple_reading(true, mode, 7200.0, frozen, bias, drift, TC_OPEN_READING_K)
    np.testing.assert_allclose(after, [700.0, TC_OPEN_READING_K, 690.0, 705.0, 700.0],
                               rtol=0, atol=1e-12)
    before = thermocouple_reading(true, mode, -60.0, frozen, bias, drift, TC_OPEN_READING_K)
    np.testing.assert_array_equal(before, true)


def test_a_stuck_thermocouple_freezes_at_its_onset_step():
    faults = sensor_faults([SensorOverride(2, TC_STUCK, onset_s=120.0)], 60.0, n_zones=4)
    tc = Thermocouples(faults, 60.0)
    readings = [tc.read(np.full((8, 1), 700.0 - k), k)[1, 0] for k in range(5)]
    assert readings == [700.0, 699.0, 698.0, 698.0, 698.0]


def test_a_blanket_thermocouple_fault_changes_the_blanket_reading_only():
    """The batch's rows: the zone thermocouples, then the blankets'; a blanket
    thermocouple stuck at 2 min freezes its blanket's reading, not its zone's."""
    faults = sensor_faults([SensorOverride(2, TC_STUCK, onset_s=120.0, blanket=True)], 60.0,
                           n_zones=4)
    assert faults.mode.shape == (8, 1) and faults.blanket_mode[1, 0] == TC_STUCK
    assert not faults.zone_mode.any()
    tc = Thermocouples(faults, 60.0)
    zone, blanket, second = zip(*(tc.read_all(np.full((4, 1), 700.0 - k),
                                              np.full((4, 1), 800.0 - k), k)
                                  for k in range(5)), strict=True)
    assert second == (None,) * 5  # one element per zone
    assert [z[1, 0] for z in zone] == [700.0, 699.0, 698.0, 697.0, 696.0]
    assert [b[1, 0] for b in blanket] == [800.0, 799.0, 798.0, 798.0, 798.0]
    assert [b[0, 0] for b in blanket] == [800.0, 799.0, 798.0, 797.0, 796.0]


def test_sensor_faults_refuse_bad_arrays():
    with pytest.raises(ValueError, match="mode = 7 is not a thermocouple mode"):
        SensorFaults(np.full((2, 1), 7), np.zeros((2, 1), int), np.zeros((2, 1)),
                     np.zeros((2, 1)))
    with pytest.raises(ValueError, match=r"onset_step has shape \(3, 1\)"):
        SensorFaults(np.zeros((2, 1), int), np.zeros((3, 1), int), np.zeros((2, 1)),
                     np.zeros((2, 1)))


# --------------------------------------------------------------------------- the observer

def test_the_kalman_gain_is_python_controls():
    control = pytest.importorskip("control")
    phi, _, c = nominal_model(PARAMS, 60.0)
    gain, P = kalman_gain(phi, c, 0.01, 0.5)
    C = np.zeros((len(c), phi.shape[0]))
    C[np.arange(len(c)), c] = 1.0
    # python-control's dlqe: the predictor gain A P C^T (C P C^T + R)^-1 and the same P
    L_pred, P_ctrl, _ = control.dlqe(phi, np.eye(phi.shape[0]), C, 0.01**2 * np.eye(phi.shape[0]),
                                     0.5**2 * np.eye(len(c)))
    np.testing.assert_allclose(P_ctrl, P, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(L_pred, phi @ gain, rtol=1e-6, atol=1e-12)


@pytest.mark.slow
def test_the_observer_of_the_exact_plant_has_no_residual():
    """On the nominal plant (the observer's own model, its own initial state) every
    residual is rounding only, and nothing is flagged."""
    summary = _run([], hours=50.0)
    assert summary.residual_max_K.max() < 1e-9
    assert np.isnan(summary.sensor_time_s).all()


def test_the_disturbance_states_are_constant_and_enter_at_the_zone_element():
    design = observer_design(PARAMS, PROFILE, 60.0, 0.01, 0.5, 0.001)
    nT = design.n_states - len(design.c)
    np.testing.assert_array_equal(design.phi[nT:, nT:], np.eye(len(design.c)))
    np.testing.assert_array_equal(design.phi[design.c, nT + np.arange(len(design.c))], 1.0)
    assert not design.phi[nT:, :nT].any() and not design.gamma[nT:].any()


# --------------------------------------------------------------------------- detection

@pytest.mark.parametrize("spec, delay_s", [
    ("tc_open:7@5h", 0.0),          # out of the plausible range at once
    ("tc_bias:15:5@5h", 0.0),       # the residual jumps at the onset sample
    ("tc_bias:4:-20@100h", 0.0),
    ("tc_stuck:12@5h", 600.0),      # frozen for flatline_samples = 10 samples
])
def test_abrupt_thermocouple_faults_are_flagged_and_only_those(spec, delay_s):
    fault = parse_fault(spec)
    summary = _run([spec], hours=fault.onset_s / 3600.0 + 2.0)
    flagged = np.flatnonzero(~np.isnan(summary.sensor_time_s[:, 0])) + 1
    assert flagged.tolist() == [fault.zones[0]]
    assert summary.sensor_time_s[fault.zones[0] - 1, 0] == fault.onset_s + delay_s


@pytest.mark.slow
def test_a_flagged_thermocouple_costs_little_on_the_nominal_plant():
    """The observer's estimate stands in for the lost reading; the zone is not heated
    blind. On the nominal plant (exact model) the peak-to-peak stays within 1 point of
    the fault-free cooldown's median over 5 hot shutdowns 1 uK apart (one run is one
    phase of a chaotic relay cycle: docs/controller.md, Exchange order); the paper's
    controller, which trusts the reading, goes far out."""
    starts = [replace(PROFILE, peak_K=PROFILE.peak_K + i * 1e-6) for i in range(5)]
    nominal = float(np.median([
        _ppk(simulate(PARAMS, start, controller_preset("robust"))[0])[0] for start in starts]))
    for spec in ("tc_open:7@5h", "tc_bias:15:-5@5h", "tc_stuck:16@100h"):
        robust = _ppk(_run([spec]))[0]
        assert robust < nominal + 1.0, (spec, robust, nominal)
    assert _ppk(_run(["tc_open:7@5h"], controller="paper"))[0] > 500.0


@pytest.mark.slow
@pytest.mark.parametrize("specs", [["airgap:3"], ["airgap:15,16"], ["loss_lower:7"],
                                   ["failed:14,15,16,17"], ["stuck_on:5"]])
def test_plant_faults_raise_no_thermocouple_alarm(specs):
    """The jump thresholds clear what the campaign's plant faults do to the residuals
    (they move as far as a drift would: the level test stays off)."""
    summary = _run(specs)
    assert np.isnan(summary.sensor_time_s).all()


def test_a_drift_the_observer_absorbs_is_flagged_by_the_relaxed_blanket():
    """The observer's disturbance states absorb a drift (the residual stays near 0.2 K),
    as they absorb a plant fault; the relaxed blanket, a second reading of the element,
    flags it (1 K/h from 5 h: about 1 K off an hour after the onset). With the test off
    (``blanket_check_K`` 1000 K) nothing is flagged: the earlier limit."""
    summary = _run(["tc_drift:7:1@5h"], hours=50.0)
    flagged = np.flatnonzero(np.isfinite(summary.sensor_time_s[:, 0]))
    assert flagged.tolist() == [6]
    assert 5 * 3600.0 < summary.sensor_time_s[6, 0] < 7 * 3600.0
    # until then the residual test alone sees nothing
    before = _run(["tc_drift:7:1@5h"], hours=np.floor(summary.sensor_time_s[6, 0] / 3600.0))
    assert np.isnan(before.sensor_time_s).all() and before.residual_max_K[6, 0] < 0.5
    core = to_core(parse_faults(["tc_drift:7:1@5h"]), 60.0)
    off, _ = simulate(PARAMS, PROFILE, controller_preset("robust", blanket_check_K=1000.0),
                      duration_s=50 * 3600.0, **core)
    assert np.isnan(off.sensor_time_s).all()


def test_the_relaxed_blanket_rules_by_hand():
    """Settling: counted from the first still sample at least ``min_off`` samples off,
    kept while still, reset by a pulse or a move; the share and the mismatch of a
    blanket 10 K below an element 300 K above ambient (share 1/30), and a reading
    2 K high."""
    settle = rules.blanket_settled
    exact = (0.2, 0.2)
    assert settle(0, 4, 0.01, 5, exact) == 0  # too soon after the pulse
    assert settle(0, 5, 0.5, 5, exact) == 0  # still moving
    assert settle(0, 6, 0.1, 5, exact) == 6  # settles now
    assert settle(6, 9, 0.1, 5, exact) == 6  # stays settled
    assert settle(6, 10, 0.3, 5, exact) == 0  # moved again
    assert settle(6, 0, 0.0, 5, exact) == 0  # heated
    assert settle(0, 7, np.nan, 5, exact) == 0  # no blanket reading before
    # through noise: settling takes the tighter bound, staying settled the wider one
    noisy = (0.82, 1.79)
    assert settle(0, 15, 1.2, 15, noisy) == 0  # an air gap's blanket, still cooling
    assert settle(0, 15, 0.5, 15, noisy) == 15
    assert settle(15, 40, 1.2, 15, noisy) == 15  # a noisy move keeps a long rest read
    assert settle(15, 41, 1.9, 15, noisy) == 0  # beyond what the noise can move
    ambient = 298.15
    element = ambient + 300.0
    share = rules.relaxed_share(element, element - 10.0, ambient)
    assert share == pytest.approx(1.0 / 30.0)
    assert rules.relaxed_mismatch(element, element - 10.0, share, ambient) == pytest.approx(0.0)
    # a thermocouple 2 K high: the blanket reads about 2 K below what it predicts
    assert rules.relaxed_mismatch(element + 2.0, element - 10.0, share, ambient) \
        == pytest.approx(-2.0 * (1.0 - share))


def test_the_proof_test_rules_by_hand():
    """The proof test's clock counts the samples the heater drew since its blanket last
    read relaxed for ``persistence`` samples running; at the interval the heater is held
    off (``proof_due``); a relaxed run that long restarts the clock, and so does a hold
    longer than ``max_off + persistence`` samples that never read (an air gap's blanket),
    so that one unreadable blanket does not keep its heater off."""
    unread = rules.proof_unread
    persistence, proof, max_off = 3, 60, 15
    assert unread(10, False, True, 0, 0, persistence, proof, max_off) == 11  # drew
    assert unread(10, False, False, 4, 0, persistence, proof, max_off) == 10  # resting
    assert unread(10, True, False, 15, 15, persistence, proof, max_off) == 10  # one read
    assert unread(10, True, False, 17, 15, persistence, proof, max_off) == 0  # three
    assert unread(60, False, False, 18, 0, persistence, proof, max_off) == 60  # held off
    assert unread(60, False, False, 19, 0, persistence, proof, max_off) == 0  # spent
    assert unread(60, False, False, 19, 0, persistence, 0, max_off) == 60  # no proofs
    assert not rules.proof_due(59, proof) and rules.proof_due(60, proof)
    assert not rules.proof_due(10_000, 0)


def test_the_robust_design_thresholds_are_the_studys_shape():
    """Per half, upper above lower (what an air gap does to the jumps, per half)."""
    upper, lower = ROBUST_JUMP_THRESHOLDS_K[:10], ROBUST_JUMP_THRESHOLDS_K[10:]
    assert len(set(upper)) == 1 and len(set(lower)) == 1 and upper[0] > lower[0]
    cp = controller_preset("robust")
    assert cp.sensor_check and cp.residual_threshold_K == (1000.0,) * 20


def test_controller_parameters_name_bad_thermocouple_settings():
    with pytest.raises(ValueError, match="jump_threshold_K has 3 entries"):
        ControllerParameters(jump_threshold_K=(1.0,) * 3)
    with pytest.raises(ValueError, match="residual_persistence"):
        ControllerParameters(residual_persistence=0)
    with pytest.raises(ValueError, match="reading_max_K"):
        ControllerParameters(reading_min_K=900.0, reading_max_K=800.0)


# ------------------------------------------------------------------- one rule, three engines

def _sensor_scenarios():
    rows = [StudyRow("open", "tc_open", k=1, onset_s=3 * 3600.0),
            StudyRow("bias", "tc_bias", k=1, factor=-6.0, onset_s=2 * 3600.0),
            StudyRow("stuck", "tc_stuck", k=1, onset_s=3600.0),
            StudyRow("drift", "tc_drift", k=1, factor=3.0, onset_s=3600.0),
            StudyRow("pair", "tc_open", k=2, onset_s=3 * 3600.0),
            StudyRow("nominal", "nominal"),
            StudyRow("blanket open", "btc_open", k=1, onset_s=3 * 3600.0),
            StudyRow("blanket stuck", "btc_stuck", k=1, onset_s=2 * 3600.0),
            StudyRow("blanket bias", "btc_bias", k=1, factor=-30.0, onset_s=3 * 3600.0)]
    return [(rows[0], 6, 1), (rows[1], 14, 2), (rows[2], 2, 1), (rows[3], 9, 1),
            (rows[4], 40, 1), (rows[5], 0, 3), (rows[6], 4, 1), (rows[7], 16, 1),
            (rows[8], 4, 2)]


@pytest.mark.parametrize("controller", ["robust", "paper"])
def test_the_kernel_equals_the_loop_for_sensor_faults(controller):
    from turbineshell.batch import simulate_batch

    cp = controller_preset(controller)
    scenarios = _sensor_scenarios()
    loop = run_batch(PARAMS, PROFILE, cp, scenarios, 7, duration_s=12 * 3600.0)
    kernel = run_batch(PARAMS, PROFILE, cp, scenarios, 7, duration_s=12 * 3600.0,
                       engine=simulate_batch)
    for key in ("relay_operations_total", "tc_flagged", "tc_false_alarms", "tc_missed"):
        np.testing.assert_array_equal(kernel[key], loop[key], err_msg=key)
    np.testing.assert_array_equal(np.nan_to_num(kernel["tc_first_detection_s"], nan=-1),
                                  np.nan_to_num(loop["tc_first_detection_s"], nan=-1))
    np.testing.assert_allclose(kernel["mid_max_m"], loop["mid_max_m"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(kernel["false_alarms"], loop["false_alarms"])
    if controller == "robust":  # every faulty thermocouple flagged, the drift's and the
        # blankets' too (FAULT_BLANKET, their expected latch: no false alarm); the biased
        # blanket by its pair's disagreement (blamed only after a 16 h watch, past the run)
        np.testing.assert_array_equal(loop["tc_flagged"], [1, 1, 1, 1, 2, 0, 1, 1, 1])
        assert not loop["tc_false_alarms"].any() and not loop["false_alarms"].any()
    else:
        assert not loop["tc_flagged"].any()
        np.testing.assert_array_equal(loop["tc_missed"], [1, 1, 1, 1, 2, 0, 1, 1, 1])


def test_sensor_rows_key_their_onset_and_keep_old_keys():
    row = StudyRow("b", "tc_bias", k=1, factor=-5.0, onset_s=18000.0)
    assert len(scenario_key(row, 0)) == 5
    assert scenario_key(StudyRow("f", "failed", k=1), 3) == (0, 1, 4607182418800017408, 3)
    late = StudyRow("f", "failed", k=1, onset_s=3600.0)  # any row: the kernel takes onsets
    assert scenario_key(late, 3)[:4] == scenario_key(StudyRow("f", "failed", k=1), 3)
    assert len(scenario_key(late, 3)) == 5
    assert variability(1, 1, 20, key=scenario_key(row, 0)) != variability(
        1, 1, 20, key=scenario_key(StudyRow("b", "tc_bias", k=1, factor=-5.0), 0))


@pytest.mark.slow
def test_the_held_out_false_alarm_count_through_the_kernel(capsys):
    """``sensors false-alarms --kernel``: the held-out nominal draws through the compiled
    kernel, flags and latched heater faults counted (none on these draws)."""
    from orchestration.analysis import sensors

    assert sensors.main(["false-alarms", "--kernel", "--draws", "3"]) == 0
    out = capsys.readouterr().out
    assert "3 variability draws (seed 20261215)" in out
    assert "false alarms: 0 thermocouples flagged, 0 heater faults latched" in out


def test_the_false_alarm_command_rejects_no_draws(capsys):
    from orchestration.analysis import sensors

    with pytest.raises(SystemExit) as err:
        sensors.main(["false-alarms", "--kernel", "--draws", "0"])
    assert err.value.code == 2 and "--draws 0 must be >= 1" in capsys.readouterr().err


# ------------------------------------------------------------- noise and quantisation

def test_the_noise_stream_is_the_same_in_numpy_and_numba():
    """One draw per (seed, step, thermocouple), whatever the engine: numpy arrays, numpy
    scalars and the compiled rule give the same bits; the draws have mean 0 and variance 1
    and are bounded by sqrt(12); another seed, step or channel gives another draw."""
    import numba

    compiled = numba.njit(rules.noise_normal)
    seeds, channels = np.arange(6)[None, :], np.arange(40)[:, None]
    with np.errstate(all="raise"):  # the ufuncs wrap without a warning
        batch = rules.noise_normal(seeds, 17, channels)
        one = rules.noise_normal(np.int64(3), 17, 5)
    loop = np.array([[compiled(s, 17, c) for s in range(6)] for c in range(40)])
    np.testing.assert_array_equal(batch, loop)
    assert one == batch[5, 3]
    many = rules.noise_normal(np.arange(50_000)[None, :], 3, np.arange(4)[:, None])
    assert abs(many.mean()) < 0.01 and abs(many.std() - 1.0) < 0.01
    assert np.abs(many).max() <= 12 ** 0.5
    assert len({batch[5, 3], rules.noise_normal(4, 17, 5), rules.noise_normal(3, 18, 5),
                rules.noise_normal(3, 17, 6)}) == 4


def test_a_transmitter_adds_noise_and_quantises():
    """``transmitted``: the signal plus sigma times the draw, rounded to the resolution
    (halves up); a zero resolution leaves it unrounded, a zero sigma adds nothing; an
    open circuit (full scale) and a stuck output (its frozen reading) pass exactly."""
    def sent(value, draw, sigma, resolution, mode=0, elapsed=-1.0):
        return rules.transmitted(value, mode, elapsed, draw, sigma, resolution)

    value = np.array([700.04, 700.06, 700.26, -0.04])
    np.testing.assert_allclose(sent(value, np.zeros(4), 0.0, 0.1), [700.0, 700.1, 700.3, 0.0],
                               rtol=0, atol=1e-9)
    np.testing.assert_array_equal(sent(np.array([0.25, -0.25, 0.2]), np.zeros(3), 0.0, 0.5),
                                  [0.5, 0.0, 0.0])
    np.testing.assert_array_equal(sent(value, np.ones(4), 0.0, 0.0), value)
    np.testing.assert_allclose(sent(value, np.full(4, 2.0), 0.25, 0.0), value + 0.5, rtol=0,
                               atol=1e-12)
    mode = np.array([TC_OPEN, TC_STUCK, TC_OFFSET, TC_STUCK])
    np.testing.assert_allclose(sent(value, np.full(4, 2.0), 0.25, 0.0, mode,
                                    np.array([0.0, 60.0, 60.0, -60.0])),
                               [700.04, 700.06, 700.76, 0.46], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"sigma_K = -1.0 is outside the allowed range"):
        SensorNoise(-1.0)
    with pytest.raises(ValueError, match="seeds: -2 is negative"):
        SensorNoise(0.1, seeds=(-2,))


def test_a_stuck_transmitter_repeats_its_noisy_reading():
    """With noise, a stuck thermocouple freezes at the noisy reading of its onset step and
    repeats it exactly (what the flatline test looks for); a healthy one keeps moving."""
    faults = sensor_faults([SensorOverride(2, TC_STUCK, onset_s=120.0)], 60.0, n_zones=4)
    tc = Thermocouples(faults, 60.0, SensorNoise(0.2, 0.1, seeds=(9,)))
    readings = np.array([tc.read(np.full((8, 1), 700.0), k)[:2, 0] for k in range(6)])
    assert len(set(readings[2:, 1])) == 1 and len(set(readings[:3, 1])) > 1
    assert len(set(readings[:, 0])) > 1
    np.testing.assert_allclose(readings, 700.0, rtol=0, atol=0.2 * 12 ** 0.5 + 0.05)


@pytest.mark.parametrize("controller", ["robust", "paper"])
def test_the_kernel_equals_the_loop_with_noise(controller):
    """Noise of 0.2 K and a 0.1 K resolution on every thermocouple, a seed per run: the
    compiled kernel and the in-process loop make the same relay operations, latches and
    flags, and the same deflection extremes, with and without a thermocouple fault."""
    from turbineshell.batch import simulate_batch

    cp = controller_preset(controller)
    noise = SensorNoise(0.2, 0.1, seeds=(11, 12, 13))
    specs = [[], ["tc_drift:7:1@2h"], ["btc_bias:5:-30@3h"]]
    schedules = [compile_schedule(parse_faults(s), 60.0) for s in specs]
    conditions = [PlantConditions(n_zones=20)] * 3
    loop = [simulate(PARAMS, PROFILE, cp, duration_s=8 * 3600.0, dt_s=60.0, faults=sch,
                     noise=SensorNoise(0.2, 0.1, seeds=(seed,)))[0]
            for sch, seed in zip(schedules, noise.seeds, strict=True)]
    kernel, _ = simulate_batch(PARAMS, PROFILE, cp, conditions, duration_s=8 * 3600.0,
                               dt_s=60.0, faults=schedules, noise=noise)
    for r, one in enumerate(loop):
        np.testing.assert_array_equal(kernel.relay_operations[:, r], one.relay_operations[:, 0])
        np.testing.assert_array_equal(kernel.fault_kind[:, r], one.fault_kind[:, 0])
        np.testing.assert_array_equal(np.nan_to_num(kernel.sensor_time_s[:, r], nan=-1),
                                      np.nan_to_num(one.sensor_time_s[:, 0], nan=-1))
        np.testing.assert_allclose(kernel.mid_max_m[r], one.mid_max_m[0], rtol=0, atol=1e-12)
    quiet, _ = simulate(PARAMS, PROFILE, cp, duration_s=8 * 3600.0, dt_s=60.0)
    assert not np.array_equal(quiet.relay_operations[:, 0], loop[0].relay_operations[:, 0])


# ------------------------------------------------- the blanket thermocouples' fail-safe

def test_an_implausible_blanket_reading_is_caught_by_each_of_its_tests():
    """``rules.blanket_implausible``: out of range (an open circuit), frozen for the
    flatline samples, or risen by less than the least rise over a sample its heater
    has just started; a heated blanket's rise, a frozen one's without a pulse under the
    count and a held-off heater pass."""
    def implausible(blanket=700.0, flat=0, started=False, rise=80.0):
        return bool(rules.blanket_implausible(blanket, 250.0, 1400.0, flat, 10, started, rise,
                                              20.7))

    assert implausible(blanket=TC_OPEN_READING_K) and implausible(blanket=240.0)
    assert implausible(flat=10) and not implausible(flat=9)
    assert implausible(started=True, rise=0.0) and implausible(started=True, rise=20.0)
    assert not implausible(started=True, rise=62.8) and not implausible(rise=0.0)
    assert not implausible(started=True, rise=np.nan)  # the first sample: no rise yet


@pytest.mark.parametrize("spec, expected_h", [
    ("btc_open:7@5h", (5.0, 5.0)), ("btc_stuck:7@5h", (5.0, 5.2)),
    ("btc_bias:16:-300", (2.0, 2.1)), ("btc_bias:15:30", (2.0, 2.1))])
def test_the_controller_latches_a_blanket_thermocouple_fault(spec, expected_h):
    """Each blanket thermocouple fault is latched as FAULT_BLANKET on its zone alone, at
    the onset sample (range), within the flatline samples (frozen) or at the end of the
    learning (a share no blanket has), its heater then held off; nothing else latched
    and no zone thermocouple flagged."""
    cp = controller_preset("robust")
    summary, traj = simulate(PARAMS, PROFILE, cp, duration_s=8 * 3600.0, dt_s=60.0,
                             record_every=1, **to_core(parse_faults([spec]), 60.0))
    zone = parse_fault(spec).zones[0] - 1
    kinds = summary.fault_kind[:, 0]
    assert kinds[zone] == FAULT_BLANKET and (np.delete(kinds, zone) == 0).all()
    detected_h = summary.detection_time_s[zone, 0] / 3600.0
    assert expected_h[0] <= detected_h <= expected_h[1]
    assert np.isnan(summary.sensor_time_s[:, 0]).all()
    after = traj.time_s > summary.detection_time_s[zone, 0] + 60.0
    assert not traj.heater_on[after, zone, 0].any()


def test_the_check_widens_for_the_transmitters_it_is_set_for():
    """Set for noisy, quantised transmitters the check widens its jump and relaxed-blanket
    thresholds by the noise's bound on a difference of two readings (2 sqrt(12) sigma +
    q, the draws being bounded), and lengthens the flatline test so that a live reading
    repeats that long less than once in 1e12 samples; quantised without noise it is off.
    A blanket must have been off 15 min before it counts as relaxed (5 min on exact
    readings), and the watch after a relaxed-test flag lengthens with the threshold."""
    exact = controller_preset("robust")
    noisy = replace(exact, transmitter_noise_K=0.1, transmitter_resolution_K=0.1)
    bound = 2 * 12 ** 0.5 * 0.1 + 0.1
    assert noisy.noise_bound_K == pytest.approx(bound) and exact.noise_bound_K == 0.0
    np.testing.assert_allclose(np.subtract(noisy.check_jump_threshold_K,
                                           exact.check_jump_threshold_K), bound)
    assert noisy.blanket_check[0] == pytest.approx(exact.blanket_check[0] + bound)
    repeat = 0.1 / (2 * np.pi ** 0.5 * 0.1)
    n = noisy.check_flatline_samples
    assert repeat ** (n - 1) < 1e-12 <= repeat ** (n - 2) and exact.check_flatline_samples == 10
    assert (noisy.blanket_check[2], exact.blanket_check[2]) == (15, 5)
    assert noisy.blanket_check[8] / exact.blanket_check[8] == pytest.approx(
        noisy.blanket_check[0] / exact.blanket_check[0])
    assert replace(exact, transmitter_resolution_K=0.1).check_flatline_samples == 10_000_000
    draws = rules.noise_normal(np.arange(200_000), 1, 0) - rules.noise_normal(
        np.arange(200_000), 2, 0)
    assert np.abs(draws).max() * 0.1 + 0.1 <= bound  # the bound holds on the stream


# ------------------------------------------------------------------- the supervisor

def _check_sample(flagged, flag_miss, supervisor_zones, relearnt_s=np.nan):
    """One ``sample.observer_test`` of four zones whose heaters draw (no blanket relaxed),
    some flagged by the relaxed-blanket test on the mismatches ``flag_miss`` [K] (NaN: by
    another test), the shares learnt from t = 0 (or anew at ``relearnt_s``): the states
    after it, at 2 h (threshold 1.3 K, steps from 6.5 K)."""
    nz = len(flagged)
    learn_from = 0.0 if np.isnan(relearnt_s) else relearnt_s
    state = ([0.0] * nz, [0.0] * nz, [0.0] * nz, [0] * nz, [0] * nz, [700.0] * nz,
             list(flagged), list(flagged), [3600.0 if f else np.nan for f in flagged],
             [0.0] * nz, [0] * nz, [0] * nz, [690.0] * nz, [0.5] * nz, [10] * nz, [0] * nz,
             [0.0] * nz, [False] * nz, list(flag_miss), [False] * nz, [False], [np.nan],
             [learn_from], [relearnt_s], [0] * nz, [0] * nz, [0] * nz, [0] * nz)
    settings = ([1000.0] * nz, [1000.0] * nz, 3, 0.0, 10, 250.0, 1400.0, 1.3, 7200.0, 5,
                15, (0.2, 0.2), 298.15, 0.005, 0.6, 57600.0, supervisor_zones, 6.5, 0, 0.5)
    sample.observer_test(state, [700.5] * nz, [700.5] * nz, [695.0] * nz, [True] * nz,
                         [0] * nz, [np.nan] * nz, settings, 7200.0)
    return state


def test_the_supervisor_releases_flags_no_one_sensor_explains_and_learns_anew():
    """Three zones whose blankets stepped against their elements at once (relaxed-test
    flags on mismatches of tens of kelvin, as a half's lost insulation gives): the
    supervisor releases their flags (detection times too) and has every unflagged zone's
    share learnt anew from that sample; the control goes on. The same again within the
    watch on shares it had learnt anew latches the safe mode. Two such zones (a pair of
    faults, which the campaigns admit), flags on mismatches near the threshold (drifting
    thermocouples cross it where they are), a flag of another test (NaN) and a
    supervisor set to 0 leave everything alone."""
    nan = np.nan
    steps = [-40.0, -45.0, -38.0, nan]
    state = _check_sample([True, True, True, False], steps, 3)
    flagged, detected, shares, flag_miss = state[6], state[8], state[14], state[18]
    common, common_s, learn_from, relearnt, grace = state[20:25]
    assert common == [False] and np.isnan(common_s[0])
    assert learn_from == [7200.0] and relearnt == [7200.0]
    assert flagged == [False] * 4 and all(np.isnan(flag_miss)) and all(np.isnan(detected))
    assert shares == [0] * 4 and grace == [sample.RELEASE_GRACE_SAMPLES] * 3 + [0]
    state = _check_sample([True, True, True, False], steps, 3, relearnt_s=3600.0)
    assert state[20] == [True] and state[21] == [7200.0] and state[6] == [False] * 4
    for flags, misses, zones in (([True, True, False, False], [-40.0, -45.0, nan, nan], 3),
                                 ([True, True, True, False], [-1.6, -1.4, -3.8, nan], 3),
                                 ([True, True, True, False], [-40.0, -45.0, nan, nan], 3),
                                 ([True, True, True, True], [-40.0, -45.0, -38.0, -41.0], 0)):
        state = _check_sample(flags, misses, zones)
        assert state[20] == [False] and state[6] == flags and np.isnan(state[23][0])
        assert state[14] == [10] * 4


def test_the_safe_mode_switches_every_heater_off_until_the_reset():
    """In the safe mode every command is off and every reference at its minimum (the
    relays would follow readings in doubt); the explicit reset hands the heaters back to
    the cascade at the next sample, the shares to be learnt anew from then."""
    params, _ = preset()
    cp = controller_preset("robust", params, hold_min_K=900.0)  # above the shell: heat it
    ctrl = CascadedController(cp)
    t_zone = np.array(hot_shutdown_inputs()[0])[:, None]
    y_est = np.zeros((params.n_zones_per_half, 1))
    ctrl.execute(t_zone, y_est, t_blanket_K=t_zone, time_s=0.0)
    assert ctrl.heater_on.any()
    ctrl.check.safe_mode[:] = True
    ctrl.execute(t_zone, y_est, t_blanket_K=t_zone, time_s=60.0)
    assert not ctrl.heater_on.any() and (ctrl.references == cp.reference_min_K).all()
    ctrl.reset_supervisor(120.0)
    assert not ctrl.safe_mode.any() and (ctrl.check.learn_from_s == 120.0).all()
    ctrl.execute(t_zone, y_est, t_blanket_K=t_zone, time_s=120.0)
    assert ctrl.heater_on.any()


def test_a_mid_run_insulation_loss_has_the_shares_learnt_anew_in_the_kernel_and_the_loop():
    """``loss_lower:7@50h``: the lower half's blankets lose what their shares were learnt
    for, and the relaxed-blanket test flags healthy thermocouples one after another. With
    the supervisor the third pending flag has the shares learnt anew (flags released, no
    safe mode); the compiled kernel and the in-process loop do it at the same sample,
    with the same relays. Without the supervisor five healthy zones stay flagged."""
    from turbineshell.batch import simulate_batch

    params, profile = preset()
    hours = 53.0
    schedule = compile_schedule(parse_faults(["loss_lower:7@50h"]), 60.0)
    cp = controller_preset("robust", params)
    loop, _ = simulate(params, profile, cp, duration_s=hours * 3600.0, faults=schedule)
    kernel, _ = simulate_batch(params, profile, cp, [PlantConditions(n_zones=20)],
                               duration_s=hours * 3600.0, faults=[schedule])
    assert 50.0 * 3600.0 < loop.relearnt_time_s[0] < 51.0 * 3600.0
    assert np.isnan(loop.safe_time_s[0]) and not np.isfinite(loop.sensor_time_s).any()
    np.testing.assert_array_equal(kernel.relearnt_time_s, loop.relearnt_time_s)
    np.testing.assert_array_equal(kernel.safe_time_s, loop.safe_time_s)
    np.testing.assert_array_equal(kernel.relay_operations, loop.relay_operations)
    unsupervised, _ = simulate_batch(params, profile, replace(cp, supervisor_zones=0),
                                     [PlantConditions(n_zones=20)], duration_s=hours * 3600.0,
                                     faults=[schedule])
    assert np.isnan(unsupervised.relearnt_time_s).all()
    assert np.isfinite(unsupervised.sensor_time_s).sum() >= 3


@pytest.mark.parametrize("fault", ["loss_upper:7@50h", "loss_lower:7@50h"])
def test_proof_tests_let_the_supervisor_see_a_lost_insulation_through_noise(fault):
    """Through noisy transmitters (sigma = q = 0.1 K) a blanket reads relaxed only 15 min
    into a rest, and the heaters of a half whose insulation is lost at 50 h rarely rest
    that long: without proof tests the supervisor had not had the shares learnt anew
    10 h later (seeds 1-3); with them (the robust default, 1 h of heating) the busy
    heaters are held off until their blankets read, and it has, within 2.5 h."""
    core = to_core(parse_faults([fault]), 60.0)
    for seed in (1, 2, 3):
        noise = SensorNoise(0.1, 0.1, seeds=np.array([seed]))
        times = []
        for proof_s in (None, 0.0):
            cp = controller_preset("robust", PARAMS, transmitter_noise_K=0.1,
                                   transmitter_resolution_K=0.1,
                                   **({} if proof_s is None else {"blanket_proof_s": proof_s}))
            summary, _ = simulate(PARAMS, PROFILE, cp, duration_s=60 * 3600.0, noise=noise,
                                  **core)
            times.append(summary.relearnt_time_s[0])
        assert controller_preset("robust").blanket_proof_s == 3600.0
        assert 50 * 3600.0 < times[0] < 52.5 * 3600.0, (seed, times)
        assert np.isnan(times[1]), (seed, times)


# --------------------------------------------------------------------------- duplex thermocouples

def test_the_duplex_pair_rule_by_hand():
    """``sample._pair``: two agreeing elements read their mean; apart for ``persistence``
    samples the pair stands apart (the zone's single tests skipped); the observer then
    tells the element that misses its prediction by more than ``pair_K`` and
    ``PAIR_TOLD_RATIO`` times the other's, for ``persistence`` samples: that element is out
    and the single tests start afresh on the other, without a jump test for a while."""
    pair, count = [sample.PAIR_AGREE], [0]
    tests = ([False], [2], [1], [0])  # flagged, over, flat, grace
    step = (pair, count, tests, 0.5, 3)
    assert sample._pair(0, 600.0, 600.4, 600.0, *step) == (600.2, False)  # within 0.5 K
    for n in (1, 2):  # apart, not yet for persistence: the nearer, no single test
        assert sample._pair(0, 601.0, 600.0, 600.1, *step) == (600.0, True)
        assert pair == [sample.PAIR_AGREE] and count == [n]
    assert sample._pair(0, 601.0, 600.0, 600.1, *step) == (600.0, True)
    assert pair == [sample.PAIR_APART] and count == [0]
    # apart: a is 0.9 K off the prediction, b 0.1 K: 0.8 K > 0.5 K and 0.9 > 3 x 0.1
    for n in (1, 2):
        assert sample._pair(0, 601.0, 600.0, 600.1, *step) == (600.0, True)
        assert count == [n]
    # an undecided sample starts the count again (b 0.4 K off: 0.9 < 3 x 0.4)
    assert sample._pair(0, 601.0, 600.0, 600.4, *step) == (600.0, True) and count == [0]
    for _ in range(2):
        sample._pair(0, 601.0, 600.0, 600.1, *step)
    assert sample._pair(0, 601.0, 600.0, 600.1, *step) == (600.0, False)
    assert pair == [sample.PAIR_A_OUT] and count == [0]
    assert tests == ([False], [0], [0], [sample.RELEASE_GRACE_SAMPLES])
    # from then on the second element reads alone, whatever the first says
    assert sample._pair(0, 1473.15, 599.0, 600.0, *step) == (599.0, False)
    # the second out, the first reads; a zone flagged by a single test is not weighed
    assert sample._pair(0, 601.0, 0.0, 600.0, [sample.PAIR_B_OUT], [0], tests, 0.5,
                        3) == (601.0, False)
    flagged = ([True], [0], [0], [0])
    state = [sample.PAIR_AGREE], [0]
    for _ in range(5):
        assert sample._pair(0, 601.0, 600.0, 600.0, *state, flagged, 0.5, 3) == (600.0, False)
    assert state == ([sample.PAIR_AGREE], [0])


def test_duplex_faults_need_duplex_thermocouples():
    """A second element's fault (``tc2_*``) on a controller with one element per zone is
    refused by the loop, the kernel and the master's rule (``sensors.for_hardware``);
    with duplex thermocouples the first elements' faults gain healthy second elements."""
    from turbineshell.batch import simulate_batch
    from turbineshell.core.sensors import for_hardware

    faults = parse_faults(["tc2_open:7"])
    (ov,) = faults[0].overrides()
    assert ov == SensorOverride(7, TC_OPEN, onset_s=0.0, second=True)
    assert ov.variable == "T_zone2_7"
    cp = controller_preset("robust")
    with pytest.raises(ValueError, match="tc2_.*needs duplex_thermocouples"):
        simulate(PARAMS, PROFILE, cp, duration_s=3600.0, **to_core(faults, 60.0))
    with pytest.raises(ValueError, match="tc2_.*needs duplex_thermocouples"):
        simulate_batch(PARAMS, PROFILE, cp, [PlantConditions()], duration_s=3600.0,
                       faults=[compile_schedule(faults, 60.0)])
    single = sensor_faults(parse_faults(["tc_open:7"])[0].overrides(), 60.0)
    both = for_hardware(single, True)
    assert both.duplex and both.mode.shape == (60, 1)
    np.testing.assert_array_equal(both.mode[:40], single.mode)
    assert not both.second_mode.any() and for_hardware(both, False).mode.shape == (40, 1)


@pytest.fixture(scope="module")
def duplex_quiet():
    """The fault-free 30 h cooldown with duplex thermocouples (run once for the module)."""
    cp = controller_preset("robust", duplex_thermocouples=True)
    return simulate(PARAMS, PROFILE, cp, duration_s=30 * 3600.0)[0]


@pytest.mark.parametrize("specs, element", [
    (["tc_drift:7:1"], 1), (["tc_drift:7:-5@5h"], 1), (["tc_open:7@5h"], 1),
    (["tc_stuck:7@5h"], 1), (["tc2_bias:7:-20@5h"], 2), (["tc2_drift:7:0.5"], 2),
])
def test_duplex_thermocouples_tell_the_faulty_element(specs, element, duplex_quiet):
    """With duplex thermocouples the observer tells which element failed, the zone reads
    the other and costs little: the mid-span peak-to-peak at most 1 point above the
    fault-free cooldown's over 30 h (11.0 %; measured 9.9-11.9 %; one element per zone
    the +1 K/h drift gives 15.3 %); no other zone flagged."""
    cp = controller_preset("robust", duplex_thermocouples=True)
    core = to_core(parse_faults(specs), 60.0)
    summary, _ = simulate(PARAMS, PROFILE, cp, duration_s=30 * 3600.0, **core)
    quiet = duplex_quiet
    assert summary.element_out[6, 0] == element
    assert np.count_nonzero(summary.element_out) == 1
    np.testing.assert_array_equal(np.flatnonzero(~np.isnan(summary.sensor_time_s[:, 0])), [6])
    peak = uncontrolled_baseline(60.0, 300 * 3600.0).peak_m
    ppk, ppk0 = summary.peak_to_peak(peak)[0], quiet.peak_to_peak(peak)[0]
    assert ppk < ppk0 + 0.01
    assert np.isnan(quiet.sensor_time_s).all() and not quiet.element_out.any()


def test_a_duplex_pair_that_agrees_outvotes_a_blanket_biased_from_the_start():
    """A blanket thermocouple 30 K high from t = 0 is learnt into its zone's share; as the
    zone cools the mismatch grows as a drift's would (the campaign's worst such case, a
    zone whose blanket sits looser than nominal, contact resistance x1.4 here). One element
    takes it for a drift and the biased blanket stands in for a healthy thermocouple
    (23.2 % over 20 h); a duplex pair whose elements agree outvotes the blanket, which is
    blamed (FAULT_BLANKET, heater held off; 9.2 %)."""
    core = to_core(parse_faults(["airgap:15:1.4", "btc_bias:15:30"]), 60.0)
    peak = uncontrolled_baseline(60.0, 300 * 3600.0).peak_m
    runs = {}
    for duplex in (False, True):
        cp = controller_preset("robust", duplex_thermocouples=duplex)
        runs[duplex], _ = simulate(PARAMS, PROFILE, cp, duration_s=20 * 3600.0, **core)
    single, pair = runs[False], runs[True]
    for s in (single, pair):  # the relaxed test flags zone 15, and no other zone
        np.testing.assert_array_equal(np.flatnonzero(~np.isnan(s.sensor_time_s[:, 0])), [14])
    assert single.fault_kind[14, 0] == FAULT_NONE  # taken for a drift: the blanket stands in
    assert pair.fault_kind[14, 0] == FAULT_BLANKET and not pair.element_out.any()
    assert np.count_nonzero(pair.fault_kind) == 1
    assert pair.peak_to_peak(peak)[0] < single.peak_to_peak(peak)[0] - 0.05


@pytest.mark.parametrize("sigma", [0.0, 0.1])
def test_the_kernel_equals_the_loop_with_duplex_thermocouples(sigma):
    """The kernel reads the second elements on their own channels (faults and noise) and
    runs the pair rule the loop runs: the same relays, flags and detection times."""
    from turbineshell.batch import simulate_batch

    cp = controller_preset("robust", duplex_thermocouples=True, transmitter_noise_K=sigma,
                           transmitter_resolution_K=sigma)
    rows = [StudyRow("drift", "tc_drift", k=1, factor=3.0, onset_s=3600.0),
            StudyRow("open", "tc_open", k=1, onset_s=3 * 3600.0),
            StudyRow("2drift", "tc2_drift", k=1, factor=-2.0, onset_s=3600.0),
            StudyRow("2stuck", "tc2_stuck", k=1, onset_s=2 * 3600.0),
            StudyRow("nominal", "nominal")]
    scenarios = [(rows[0], 6, 1), (rows[1], 14, 2), (rows[2], 2, 1), (rows[3], 9, 1),
                 (rows[4], 0, 3)]
    noise = {"noise": (sigma, sigma)} if sigma else {}
    loop = run_batch(PARAMS, PROFILE, cp, scenarios, 7, duration_s=12 * 3600.0, **noise)
    kernel = run_batch(PARAMS, PROFILE, cp, scenarios, 7, duration_s=12 * 3600.0,
                       engine=simulate_batch, **noise)
    for key in ("relay_operations_total", "tc_flagged", "tc_false_alarms", "tc_missed"):
        np.testing.assert_array_equal(kernel[key], loop[key], err_msg=key)
    np.testing.assert_array_equal(np.nan_to_num(kernel["tc_first_detection_s"], nan=-1),
                                  np.nan_to_num(loop["tc_first_detection_s"], nan=-1))
    np.testing.assert_allclose(kernel["mid_max_m"], loop["mid_max_m"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(loop["tc_flagged"], [1, 1, 1, 1, 0])
    assert not loop["tc_false_alarms"].any() and not loop["tc_missed"].any()


def test_the_duplex_campaign_key_and_option(tmp_path):
    """``duplex_thermocouples`` in a campaign: applied to its controller, in the stored
    definition only when true (older stores keep theirs), named in the report, a TOML
    bool only; ``--duplex-thermocouples`` overrides the file."""
    import json

    from orchestration.campaign import report
    from orchestration.campaign.cli import build_parser
    from orchestration.campaign.definition import CampaignError, load_campaign

    def toml(name, head, kind="tc2_drift"):
        path = tmp_path / name
        path.write_text(f"[campaign]\nname = \"duplex\"\nduration_h = 1\n{head}\n"
                        f"[[row]]\nname = \"drift\"\nkind = \"{kind}\"\nk = 1\n"
                        "factor = 1.0\n")
        return path

    on = load_campaign(toml("on.toml", "duplex_thermocouples = true"))
    off = load_campaign(toml("off.toml", "duplex_thermocouples = false", "tc_drift"))
    assert on.controller_parameters(PARAMS).duplex_thermocouples is True
    assert '"duplex_thermocouples": true' in on.to_json()
    assert not off.controller_parameters(PARAMS).duplex_thermocouples
    assert "duplex_thermocouples" not in off.to_json()
    assert report._controller_label(json.loads(on.to_json())) == \
        "`robust`, isolation contactors, duplex thermocouples"
    with pytest.raises(CampaignError, match="duplex_thermocouples = 'yes' must be a TOML bool"):
        load_campaign(toml("bad.toml", 'duplex_thermocouples = "yes"'))
    assert load_campaign(toml("cli.toml", ""), duplex_thermocouples=True).duplex_thermocouples
    # a row failing second elements without them is refused at load, naming the row
    with pytest.raises(CampaignError, match="row 'drift' of kind tc2_drift .* needs "
                                            "duplex_thermocouples = true"):
        load_campaign(toml("single.toml", ""))
    args = build_parser().parse_args(["run", "campaigns/sensors.toml", "--duplex-thermocouples"])
    assert args.duplex_thermocouples is True
