"""The fault schedule (issue 22): one fault list compiled once for a run's step, consumed
by the FMU master, the in-process loop and the compiled campaign kernel."""

from __future__ import annotations

import numpy as np
import pytest

from turbineshell.core import PlantConditions, preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import FAULT_FAILED, FAULT_STUCK, MODE_FULL, controller_preset
from turbineshell.core.sensors import TC_OFFSET, TC_OPEN, TC_STUCK
from turbineshell.faults import (
    FAULT_KINDS,
    FaultSchedule,
    batch_columns,
    compile_schedule,
    make_fault,
    parse_faults,
    to_core,
)
from turbineshell.scenarios import StudyRow, variability

DT = 60.0


def _example(kind: str, onset_s: float):
    k = FAULT_KINDS[kind]
    zones = (7,) if k.takes_zones else ()
    factor = {"airgap": 20.0, "loss_lower": 6.0, "loss_upper": 2.0, "tc_bias": 5.0,
              "tc_drift": 1.0, "btc_bias": -30.0, "tc2_bias": -5.0, "tc2_drift": 2.0}.get(kind)
    return make_fault(kind, zones, factor, onset_s)


@pytest.mark.parametrize("kind", list(FAULT_KINDS))
def test_every_kind_has_its_onset_step_in_the_schedule(kind):
    """Onsets are whole steps (rounded up) for every kind: plant faults by step, input
    forcing per zone, thermocouple faults per zone."""
    fault = _example(kind, 5400.0 + 1.0)  # 90 min and a second: step 91
    s = compile_schedule([fault], DT)
    k = FAULT_KINDS[kind]
    if k.forced_input is not None:
        assert s.forced_input[6] == int(k.forced_input) and s.forced_step[6] == 91
        assert s.plant_steps == () and s.sensor_faults is None
    elif k.sensor_mode is not None:  # the zone thermocouples' rows, the blankets', the
        # duplex thermocouples' second elements'
        row = 6 + {"blanket thermocouple": s.n_zones,
                   "second thermocouple element": 2 * s.n_zones}.get(k.device, 0)
        assert s.sensor_faults.mode[row, 0] == k.sensor_mode
        assert s.sensor_faults.onset_step[row, 0] == 91
        assert (s.sensor_faults.mode != 0).sum() == 1
        assert s.plant_steps == () and (s.forced_input == -1).all()
    else:
        assert [step for step, _ in s.plant_steps] == [91]
        assert s.conditions() == compile_schedule([], DT).conditions()  # not yet at t = 0
        (change,) = s.changes()
        assert change.step == 91 and change.conditions[0] == compile_schedule(
            [_example(kind, 0.0)], DT).conditions()
    assert not s.from_start or k.sensor_mode is not None
    assert s.expected_latch[6 if k.takes_zones else 0] == k.latch


def test_a_stuck_relay_is_an_input_forcing_only():
    s = compile_schedule(parse_faults(["stuck_on:7@50h", "stuck_off:4"]), DT)
    assert not any(s.conditions().heater_stuck_on)
    assert s.changes() == ()
    assert s.input_forcing() == [(3, False, 0), (6, True, 3000)]
    assert s.expected_latch[6] == FAULT_STUCK and s.expected_latch[3] == FAULT_FAILED


def test_the_schedule_holds_every_kind_of_effect():
    faults = parse_faults(["failed:15", "airgap:3:20@10h", "stuck_on:7@5h", "tc_open:2@1h",
                           "tc_stuck:5", "tc_drift:9:3.6@2h", "loss_lower:1.5@2h"])
    s = compile_schedule(faults, DT)
    assert isinstance(s, FaultSchedule) and s.specs == tuple(f.spec for f in faults)
    assert [step for step, _ in s.plant_steps] == [0, 120, 600]
    assert s.conditions().heater_failed[14] and s.parameter_changes()[120] == {
        "loss_lower_factor": 1.5}
    modes = s.sensor_faults.mode[:, 0]
    assert (modes[1], modes[4], modes[8]) == (TC_OPEN, TC_STUCK, TC_OFFSET)
    assert s.sensor_faults.drift_K_per_s[8, 0] == pytest.approx(1e-3)
    args = to_core(faults, DT)
    np.testing.assert_array_equal(args["input_override"][:, 0], s.forced_input)
    np.testing.assert_array_equal(args["input_override_step"][:, 0], s.forced_step)


def test_the_loop_takes_the_schedule_as_to_core_gives_it():
    """``simulate(faults=schedule)`` is the loop with the schedule's arguments, and the
    loop's trajectory holds NaN where a thermocouple was never flagged."""
    p, profile = preset()
    cp = controller_preset("robust", mode=MODE_FULL)
    faults = parse_faults(["stuck_on:7@1h", "failed:15", "tc_open:3@2h", "airgap:4@1h"])
    schedule = compile_schedule(faults, DT)
    a, ta = simulate(p, profile, cp, duration_s=4 * 3600.0, dt_s=DT, record_every=1,
                     faults=schedule)
    b, tb = simulate(p, profile, cp, duration_s=4 * 3600.0, dt_s=DT, record_every=1,
                     **to_core(faults, DT))
    np.testing.assert_array_equal(ta.shell_K, tb.shell_K)
    np.testing.assert_array_equal(ta.heater_on, tb.heater_on)
    np.testing.assert_array_equal(ta.sensor_time_s, a.sensor_time_s)
    assert np.isnan(ta.sensor_time_s).sum() >= 19
    with pytest.raises(ValueError, match="compiled for dt_s"):
        simulate(p, profile, cp, duration_s=3600.0, dt_s=30.0, faults=schedule)


def test_batch_columns_are_the_schedules():
    row = StudyRow("mixed", "stuck_mixed", 2)
    schedules = [row.schedule((5, 6), DT), row.schedule((6, 5), DT),
                 compile_schedule(parse_faults(["tc_bias:3:5@1h"]), DT)]
    bases = [variability(1, d, key=(1, 2)) for d in range(3)]
    cols = batch_columns(schedules, bases, DT)
    for i, s in enumerate(schedules):
        np.testing.assert_array_equal(cols.input_override[:, i], s.forced_input)
        np.testing.assert_array_equal(cols.expected_latch[:, i], s.expected_latch)
        assert cols.conditions[i] == s.conditions(bases[i])
    assert cols.sensor_faults.onset_step[2, 2] == 60 and cols.sensor_faults.mode[:, :2].sum() == 0
    late = compile_schedule(parse_faults(["stuck_on:7@1h", "loss_upper:1.5@2h"]), DT)
    (first, c0, f0), (second, c1, f1), (third, c2, f2) = batch_columns(
        [late], bases[:1], DT).segments[0]
    assert (first, second, third) == (0, 60, 120)
    assert c0 == c1 == bases[0] and c2 != c1  # the plant fault from its onset on
    assert f0[6] == -1 and f1[6] == 1 and f2[6] == 1  # the relay stuck from its onset on
    with pytest.raises(ValueError, match="compiled for its step"):
        batch_columns(schedules[:1], bases[:1], 30.0)


@pytest.mark.slow
def test_the_kernel_takes_the_schedules_as_the_loop_does():
    """The compiled kernel given the schedules equals it given their columns, and the
    loop given each schedule in its switching and latches."""
    from turbineshell.batch import simulate_batch

    p, profile = preset()
    cp = controller_preset("robust", mode=MODE_FULL)
    row = StudyRow("mixed", "stuck_mixed", 2)
    schedules = [row.schedule((5, 6), DT), compile_schedule(
        parse_faults(["failed:15", "tc_open:3@2h"]), DT)]
    bases = [variability(0, 0), variability(1, 1, key=(5, 2))]
    kw = dict(duration_s=6 * 3600.0, dt_s=DT)
    got, _ = simulate_batch(p, profile, cp, bases, faults=schedules, **kw)
    cols = batch_columns(schedules, bases, DT)
    ref, _ = simulate_batch(p, profile, cp, cols.conditions, input_override=cols.input_override,
                            sensor_faults=cols.sensor_faults, **kw)
    for name in ("mid_max_m", "relay_operations", "fault_kind", "heater_energy_J"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
    for i, (s, base) in enumerate(zip(schedules, bases, strict=True)):
        loop, _ = simulate(p, profile, cp, base, faults=s, gemm_groups=1, track_hold=False,
                           **kw)
        np.testing.assert_array_equal(got.relay_operations[:, i], loop.relay_operations[:, 0])
        np.testing.assert_array_equal(got.fault_kind[:, i], loop.fault_kind[:, 0])
        np.testing.assert_allclose(got.mid_max_m[i], loop.mid_max_m[0], rtol=1e-9)



@pytest.mark.slow
def test_a_campaign_row_with_an_onset_reaches_the_kernel_with_it():
    """run_batch hands the kernel the schedules, not their t = 0 columns: a stuck relay
    from 1 h is latched after 1 h, as in the loop given the same schedule; the loop
    engine of run_batch refuses it instead of dropping the onset."""
    from turbineshell.batch import simulate_batch
    from turbineshell.scenarios import run_batch

    p, profile = preset()
    cp = controller_preset("robust")
    late = StudyRow("late", "stuck_on", 1, onset_s=3600.0)
    kw = dict(duration_s=3 * 3600.0, dt_s=DT)
    m = run_batch(p, profile, cp, [(late, 6, 0)], 1, engine=simulate_batch, **kw)
    schedule = late.schedule(late.combination(6), DT)
    loop, _ = simulate(p, profile, cp, PlantConditions(), faults=schedule, **kw)
    assert m["first_detection_s"][0] == np.nanmin(loop.detection_time_s) >= 3600.0
    assert m["relay_operations_total"][0] == loop.relay_operations.sum()
    with pytest.raises(ValueError, match="after t = 0"):
        run_batch(p, profile, cp, [(late, 6, 0)], 1, **kw)

@pytest.mark.slow
@pytest.mark.parametrize("controller", ["robust", "paper"])
def test_the_kernel_takes_every_onset_as_the_loop_does(controller):
    """Heater, relay and plant faults that set in during the run (and two at once, and
    one past the end): the kernel's stretches give the loop's switching, latches and
    detection times, its energy and deflection to rounding."""
    from turbineshell.batch import simulate_batch

    p, profile = preset()
    cp = controller_preset(controller)
    specs = [["stuck_on:7@1h"], ["failed:3@90min"], ["stuck_off:12@2h"],
             ["airgap:4@1h"], ["loss_lower:1.8@2h", "failed:15@3h"],
             ["loss_upper:0.5@1h", "stuck_on:17@1h", "tc_bias:2:4@2h"],
             ["failed:5@9h"], ["failed:6"], []]
    schedules = [compile_schedule(parse_faults(f), DT) for f in specs]
    bases = [variability(3, d, key=(d,)) for d in range(len(specs) - 1)] + [
        variability(3, 6, key=(6,))]
    kw = dict(duration_s=5 * 3600.0, dt_s=DT)
    got, _ = simulate_batch(p, profile, cp, bases, faults=schedules, **kw)
    for i, (s, base) in enumerate(zip(schedules, bases, strict=True)):
        loop, _ = simulate(p, profile, cp, base, faults=s, gemm_groups=1, track_hold=False,
                           **kw)
        np.testing.assert_array_equal(got.relay_operations[:, i], loop.relay_operations[:, 0],
                                      err_msg=str(specs[i]))
        np.testing.assert_array_equal(got.fault_kind[:, i], loop.fault_kind[:, 0])
        np.testing.assert_array_equal(got.detection_time_s[:, i], loop.detection_time_s[:, 0])
        np.testing.assert_allclose(got.heater_energy_J[i], loop.heater_energy_J[0], rtol=1e-12)
        np.testing.assert_allclose(got.mid_max_m[i], loop.mid_max_m[0], rtol=1e-9)
        np.testing.assert_allclose(got.blanket_max_K[i], loop.blanket_max_K[0], rtol=1e-12)
    # the onsets matter: the stuck relay is latched an hour in, not at the start, and
    # the heater that fails past the end leaves the run as the nominal one
    if cp.accommodation:
        assert got.detection_time_s[6, 0] >= 3600.0 and got.fault_kind[6, 0] == FAULT_STUCK
    np.testing.assert_array_equal(got.relay_operations[:, 6], got.relay_operations[:, 8])
    assert got.heater_energy_J[6] == got.heater_energy_J[8] > 0


@pytest.mark.slow
def test_one_schedule_gives_the_master_and_the_loop_the_same_run():
    """The same schedule object through the FMU master and the in-process loop: the same
    switching, temperatures within 1e-9 K, the same latches and NaN where never."""
    from orchestration.case.study import controller_fmu_parameters
    from orchestration.cosim.master import run_cosimulation
    from orchestration.interop.fmus import ensure_built

    cp = controller_preset("robust", mode=MODE_FULL)
    schedule = compile_schedule(parse_faults(
        ["stuck_on:7@5h", "failed:15", "airgap:3@4h", "tc_open:2@3h", "stuck_off:12@2h"]), DT)
    result = run_cosimulation(ensure_built(), duration_s=8 * 3600.0, dt_s=DT,
                              controller_parameters=controller_fmu_parameters(cp),
                              faults=schedule, record_every=1)
    p, profile = preset()
    summary, traj = simulate(p, profile, cp, duration_s=8 * 3600.0, dt_s=DT,
                             record_every=1, faults=schedule)
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1],
                                  traj.heater_command[:-1, :, 0])
    # the effective heater states (after the forcing and the plant's own faults), as the
    # plant reports them through its power
    np.testing.assert_array_equal(result.power_W[..., 0][1:],
                                  traj.heater_on[:-1, :, 0] * p.heater_power_W)
    np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(result.fault_kind[..., 0], summary.fault_kind[:, 0])
    np.testing.assert_array_equal(result.fault_time_s[..., 0], summary.detection_time_s[:, 0])
    np.testing.assert_array_equal(result.sensor_time_s[..., 0], summary.sensor_time_s[:, 0])
    assert np.isnan(result.fault_time_s).any() and np.isnan(result.sensor_time_s).any()
