"""The FMU co-simulation master against the in-process closed loop, and its error paths."""

from __future__ import annotations

import numpy as np
import pytest

from orchestration.case.study import controller_fmu_parameters
from orchestration.cosim.fmi import FmuCallError, FmuInstance
from orchestration.cosim.master import SimulationError, run_cosimulation
from orchestration.interop.fmus import ensure_built
from turbineshell.core import ShellParameters, preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import MODE_FULL, MODE_INNER, controller_preset
from turbineshell.core.sensors import SensorNoise
from turbineshell.faults import parse_faults, to_core
from turbineshell.fmu.build import validate

#: Every test here co-simulates through the built FMUs.
pytestmark = pytest.mark.slow

HEATER_W = ShellParameters().heater_power_W  # rated power of the default preset [W]


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


def _compare(fmus, specs, hours, mode=MODE_FULL, offset=0.0, controller="paper"):
    faults = parse_faults(specs)
    cp = controller_preset(controller, mode=mode, inner_offset_K=offset)
    result = run_cosimulation(fmus, duration_s=hours * 3600.0, dt_s=60.0,
                              controller_parameters=controller_fmu_parameters(cp),
                              faults=faults, record_every=1)
    p, profile = preset()
    summary, traj = simulate(p, profile, cp, duration_s=hours * 3600.0, dt_s=60.0,
                             record_every=1, **to_core(faults, 60.0))
    return result, summary, traj


@pytest.mark.parametrize("specs, mode, controller", [
    (["stuck_on:7@5h", "failed:15", "airgap:3@10h", "loss_lower:1.5@2h"], MODE_FULL, "paper"),
    (["stuck_on:7@5h", "failed:15", "airgap:3@10h", "loss_lower:1.5@2h"], MODE_FULL,
     "robust"),
    (["failed:15,16", "stuck_off:4@1h"], MODE_INNER, "paper"),
    (["failed:15,16", "stuck_off:4@1h", "stuck_on:12@3h"], MODE_INNER, "robust"),
])
def test_cosimulation_equals_in_process_loop(fmus, specs, mode, controller):
    """Same heater switching sequence, temperatures within 1e-9 K, same deflections; with
    the robust controller also the same latched faults, detection times and isolations
    (faults starting mid-run, accommodation acting)."""
    result, summary, traj = _compare(fmus, specs, 24.0, mode, offset=-1.0,
                                     controller=controller)
    switched = traj.heater_command[:, :, 0]
    assert switched[:-1].any(), "the case must switch heaters to be a test"
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1], switched[:-1])
    # effective heater states (after overrides and plant faults) as the plant reports them
    np.testing.assert_array_equal(result.power_W[..., 0][1:], traj.heater_on[:-1, :, 0] * HEATER_W)
    np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.blanket_K[..., 0], traj.blanket_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.deflection_m[..., 0], traj.deflection_m[:, :, 0], rtol=0,
                               atol=1e-15)
    np.testing.assert_array_equal(result.relay_operations[..., 0], summary.relay_operations[:, 0])
    assert result.time_s[-1] == 24 * 3600.0  # integer step counting: no drift
    np.testing.assert_array_equal(result.fault_kind[..., 0], summary.fault_kind[:, 0])
    latched = summary.fault_kind[:, 0] != 0
    np.testing.assert_array_equal(result.fault_time_s[..., 0][latched],
                                  summary.detection_time_s[latched, 0])
    if controller == "robust":  # the accommodation acted: a fault latched, a zone isolated
        assert latched.any() and result.isolate[..., 0][-1].any()
        np.testing.assert_array_equal(result.isolate[..., 0][-1], summary.fault_kind[:, 0] == 2)
    else:
        assert not latched.any() and not result.isolate[..., 0].any()


def test_stuck_relay_overrides_plant_input_but_not_the_controller(fmus):
    """stuck_on:7@2h forces the plant input on from 2 h; the paper's controller's command
    is its own, and the heater draws full power to the end."""
    result = run_cosimulation(
        fmus, duration_s=6 * 3600.0, dt_s=60.0, faults=parse_faults(["stuck_on:7@2h"]),
        controller_parameters=controller_fmu_parameters(controller_preset("paper")))
    assert result.heater_on[..., 0][120:-1, 6].all()
    assert not result.heater_on[..., 0][:120, 6].all()
    assert not result.heater_command[..., 0][120:-1, 6].all()  # the controller was not told
    assert (result.power_W[..., 0][121:, 6] == HEATER_W).all()


def test_robust_controller_isolates_a_relay_stuck_closed(fmus):
    """stuck_on:7@2h with the default controller: latched as stuck closed at the first
    sample at which the relay is commanded off while zone 7 draws power, and its
    contactor opened from then on, so zone 7 draws nothing; no other zone is flagged."""
    result = run_cosimulation(fmus, duration_s=6 * 3600.0, dt_s=60.0,
                              faults=parse_faults(["stuck_on:7@2h"]))
    k = int(round(result.fault_time_s[..., 0][6] / 60.0))
    assert result.fault_kind[..., 0].tolist() == [0] * 6 + [2] + [0] * 13
    assert 120 < k and result.power_W[..., 0][k, 6] == HEATER_W  # drew power while commanded off
    assert not result.heater_command[..., 0][k - 1, 6]
    assert not result.isolate[..., 0][:k, 6].any() and result.isolate[..., 0][k:, 6].all()
    assert (result.power_W[..., 0][k + 1:, 6] == 0.0).all()  # isolated: a failed heater now


def test_controller_fmu_validates(fmus):
    """fmpy validate_fmu and fmutool -check report no problem for the controller FMU."""
    assert validate(fmus["controller"]) == []


def test_controller_fmu_rejects_nan_and_bad_gain_with_discard(fmus):
    """NaN thermocouple input or an out-of-range mode: fmi2Discard with the value named."""
    with FmuInstance(fmus["controller"], "controller") as ctrl:
        ctrl.initialize()
        ctrl.set_values({"T_zone_4": float("nan")})
        with pytest.raises(FmuCallError) as err:
            ctrl.do_step(0.0, 60.0)
        assert err.value.status == 2 and "T_zone_4' = nan is invalid" in str(err.value)
        ctrl.set_values({"T_zone_4": 700.0})
        ctrl.do_step(0.0, 60.0)
        ctrl.set_values({"mode": 7})
        with pytest.raises(FmuCallError) as err:
            ctrl.do_step(60.0, 60.0)
        assert "'mode' = 7 is invalid: allowed range [0, 2]" in str(err.value)


def test_master_reports_which_fmu_and_call_failed(fmus):
    """An FMU error surfaces as SimulationError naming instance, call, time and the log."""
    with pytest.raises(SimulationError) as err:
        run_cosimulation(fmus, duration_s=3600.0, dt_s=60.0,
                         plant_parameters={"heater_power_W": -5.0})
    text = str(err.value)
    assert "'plant'" in text and "fmi2ExitInitializationMode" in text
    assert "heater_power_W' = -5 is invalid: allowed range [0, 10000000]" in text


def test_master_reports_failure_time_of_a_mid_run_error(fmus, monkeypatch):
    """A discard during the run names the instance, the call and the time step."""
    import orchestration.cosim.master as master

    original = master._apply_input_overrides

    def poison(cmd, overrides, k):  # a NaN fault parameter set mid-run through the master
        return original(cmd, overrides, k)

    monkeypatch.setattr(master, "_apply_input_overrides", poison)
    faults = parse_faults(["loss_lower:6@1h"])
    object.__setattr__(faults[0], "factor", float("nan"))  # bypass the parser's check
    with pytest.raises(SimulationError) as err:
        run_cosimulation(fmus, duration_s=2 * 3600.0, dt_s=60.0, faults=faults)
    text = str(err.value)
    assert "t = 1.000 h (step 60)" in text and "'plant'" in text and "Discard" in text
    assert "loss_lower_factor' = nan is invalid" in text


def test_master_rejects_duration_not_a_whole_number_of_steps(fmus):
    """A duration that is not a whole number of steps is refused before any FMU is loaded."""
    with pytest.raises(SimulationError, match="not a whole number"):
        run_cosimulation(fmus, duration_s=100.0, dt_s=60.0)


def test_true_deflection_uses_the_plants_beam_geometry(fmus):
    """With span_m set on the plant, the evaluation beam is that span, not the default."""
    from turbineshell.core import DeflectionModel, ShellParameters

    result = run_cosimulation(fmus, duration_s=3600.0, dt_s=60.0,
                              plant_parameters={"span_m": 8.0})
    model = DeflectionModel(ShellParameters(span_m=8.0))
    nodes = result.shell_K[..., 0][-1]
    np.testing.assert_allclose(result.deflection_m[-1, :, 0],
                               model.deflection(nodes[:12], nodes[12:]),
                               rtol=1e-12, atol=1e-18)
    default = DeflectionModel(ShellParameters()).deflection(nodes[:12], nodes[12:])
    assert not np.allclose(result.deflection_m[..., 0][-1], default)


@pytest.mark.parametrize("controller", ["paper", "robust"])
def test_one_summary_rule_for_the_loop_and_the_master(fmus, controller):
    """summary_of(trajectory) applies the loop's own summary rules: on the in-process
    loop's every-step trajectory it equals the LoopSummary the loop accumulated, and on
    the master's trajectory it gives the same extremes, relay operations, heater energy
    and latched faults. The recorded energy rows equal the plant FMU's E_heater: with
    a mid-run onset they used to read one step ahead (the fused stepper counts a step's
    energy when its inputs are set; the loop recorded after setting them)."""
    from turbineshell.core.results import summary_of

    result, summary, traj = _compare(fmus, ["failed:15", "stuck_on:7@5h"], 24.0, MODE_FULL,
                                     offset=-1.0, controller=controller)
    cp = controller_preset(controller, ShellParameters())
    for got in (summary_of(traj, cp), summary_of(result, cp)):
        np.testing.assert_allclose(got.mid_max_m, summary.mid_max_m, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.mid_min_m, summary.mid_min_m, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.abs_max_m, summary.abs_max_m, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.blanket_max_K, summary.blanket_max_K, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(got.relay_operations, summary.relay_operations)
        np.testing.assert_allclose(got.heater_energy_J, summary.heater_energy_J, rtol=1e-12)
    np.testing.assert_allclose(traj.heater_energy_J, result.heater_energy_J, rtol=1e-12,
                               atol=1e-3)
    assert summary.relay_operations.sum() > 0
    mine = summary_of(result, cp)
    np.testing.assert_array_equal(mine.fault_kind, summary.fault_kind)
    np.testing.assert_array_equal(np.isnan(mine.detection_time_s),
                                  np.isnan(summary.detection_time_s))


@pytest.mark.parametrize("controller", ["robust", "paper"])
def test_jacobi_cosimulation_equals_in_process_jacobi_loop(fmus, controller):
    """The master's Jacobi exchange (libcosim's, one step late) against the in-process
    loop's ``scheme="jacobi"``: the same commands, plant inputs, temperatures, relay
    operations and latched faults, with faults mid-run, a stuck relay isolated late and
    a thermocouple fault."""
    specs = ["stuck_on:7@5h", "failed:15", "airgap:3@10h", "tc_bias:12:6@8h"]
    faults = parse_faults(specs)
    cp = controller_preset(controller)
    result = run_cosimulation(fmus, duration_s=24 * 3600.0, dt_s=60.0,
                              controller_parameters=controller_fmu_parameters(cp),
                              faults=faults, record_every=1, scheme="jacobi")
    p, profile = preset()
    summary, traj = simulate(p, profile, cp, duration_s=24 * 3600.0, dt_s=60.0,
                             record_every=1, scheme="jacobi", **to_core(faults, 60.0))
    assert traj.heater_command[:-1, :, 0].any(), "the case must switch heaters to be a test"
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1],
                                  traj.heater_command[:-1, :, 0])
    np.testing.assert_array_equal(result.power_W[..., 0][1:],
                                  traj.heater_on[:-1, :, 0] * HEATER_W)
    np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(result.relay_operations[..., 0], summary.relay_operations[:, 0])
    np.testing.assert_array_equal(result.fault_kind[..., 0], summary.fault_kind[:, 0])
    if controller == "robust":  # it learnt the latency and still latched the stuck relay
        assert summary.fault_kind[6, 0] == 2 and result.isolate[..., 0][-1, 6]


@pytest.mark.parametrize("controller", ["robust", "paper"])
def test_cosimulation_equals_in_process_loop_for_thermocouple_faults(fmus, controller):
    """Thermocouple faults of every kind, injected between the plant and the estimator
    and controller FMUs by the master: the same commands, temperatures, estimates and
    flagged thermocouples (with their detection times) as the in-process loop; blanket
    thermocouple faults (the cutout's reading) alike, latched as FAULT_BLANKET."""
    specs = ["tc_open:7@2h", "tc_bias:12:6@5h", "tc_stuck:3@1h", "tc_drift:15:3@4h",
             "btc_bias:5:-30@3h", "btc_stuck:18@2h", "btc_open:9@6h"]
    result, summary, traj = _compare(fmus, specs, 12.0, controller=controller)
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1],
                                  traj.heater_command[:-1, :, 0])
    np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.deflection_estimate_m[..., 0][:-1],
                               traj.deflection_estimate_m[:-1, :, 0], rtol=0, atol=1e-15)
    # NaN where never, in both (the master converts the FMU's -1)
    np.testing.assert_array_equal(result.sensor_time_s[..., 0], summary.sensor_time_s[:, 0])
    flagged = np.nan_to_num(summary.sensor_time_s[:, 0], nan=-1.0)
    np.testing.assert_array_equal(result.fault_kind[..., 0], summary.fault_kind[:, 0])
    if controller == "robust":  # open, bias, stuck and (the relaxed blanket) drift, and
        # zone 5 whose blanket reads 30 K low (the pair disagree: watched 16 h before the
        # blanket is blamed, past this run)
        assert sorted(np.flatnonzero(flagged >= 0) + 1) == [3, 5, 7, 12, 15]
        # the blanket thermocouples latched: frozen, open
        assert sorted(np.flatnonzero(summary.fault_kind[:, 0] == 3) + 1) == [9, 18]
    else:
        assert (flagged < 0).all() and not summary.fault_kind.any()


def test_controller_fmu_refuses_a_new_observer_during_a_run(fmus):
    """The observer is designed at initialisation: changing its noise during a run is
    refused (fmi2Discard, the names logged) and nothing changes; the thresholds are
    tunable and the run goes on."""
    with FmuInstance(fmus["controller"], "controller") as ctrl:
        ctrl.initialize()
        ctrl.do_step(0.0, 60.0)
        ctrl.set_values({"observer_process_noise_K": 0.1})
        with pytest.raises(FmuCallError) as err:
            ctrl.do_step(60.0, 60.0)
        assert err.value.status == 2
        assert "observer_process_noise_K cannot change during a run" in str(err.value)
        ctrl.set_values({"observer_process_noise_K": 0.01, "tc_jump_3": 5.0})
        ctrl.do_step(60.0, 60.0)
        assert ctrl.get_values(["tc_fault_time_3"])["tc_fault_time_3"] == -1.0


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_cosimulation_equals_in_process_loop_with_noise(fmus, scheme):
    """Noisy, quantised thermocouples (0.2 K, 0.1 K steps, one seed): the master draws
    what the in-process loop draws, so the commands, temperatures, latches and flags stay
    equal through the FMUs, in both exchange orders."""
    specs = ["tc_drift:15:3@2h", "btc_stuck:4@1h"]
    noise = SensorNoise(0.2, 0.1, seeds=(2026,))
    cp = controller_preset("robust")
    faults = parse_faults(specs)
    result = run_cosimulation(fmus, duration_s=6 * 3600.0, dt_s=60.0,
                              controller_parameters=controller_fmu_parameters(cp),
                              faults=faults, record_every=1, scheme=scheme, noise=noise)
    p, profile = preset()
    summary, traj = simulate(p, profile, cp, duration_s=6 * 3600.0, dt_s=60.0,
                             record_every=1, scheme=scheme, noise=noise,
                             **to_core(faults, 60.0))
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1],
                                  traj.heater_command[:-1, :, 0])
    np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(result.fault_kind[..., 0], summary.fault_kind[:, 0])
    np.testing.assert_array_equal(result.sensor_time_s[..., 0], summary.sensor_time_s[:, 0])
    assert summary.fault_kind[3, 0] == 3 and summary.sensor_time_s[14, 0] > 2 * 3600.0


def test_cosimulation_equals_in_process_loop_with_duplex_thermocouples(fmus):
    """Duplex thermocouples through noise (0.1 K, 0.1 K steps): the master reads each
    zone's second element through its own faults and transmitter into the controller's
    ``T_zone2``, the controller FMU arbitrates as the loop does: the same commands,
    temperatures and flags, a drifting first element and an open second one each
    flagged."""
    specs = ["tc_drift:15:3@2h", "tc2_open:4@1h"]
    noise = SensorNoise(0.1, 0.1, seeds=(2027,))
    cp = controller_preset("robust", duplex_thermocouples=True, transmitter_noise_K=0.1,
                           transmitter_resolution_K=0.1)
    faults = parse_faults(specs)
    result = run_cosimulation(fmus, duration_s=6 * 3600.0, dt_s=60.0,
                              controller_parameters=controller_fmu_parameters(cp),
                              faults=faults, record_every=1, noise=noise)
    p, profile = preset()
    summary, traj = simulate(p, profile, cp, duration_s=6 * 3600.0, dt_s=60.0,
                             record_every=1, noise=noise, **to_core(faults, 60.0))
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1],
                                  traj.heater_command[:-1, :, 0])
    np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(result.sensor_time_s[..., 0], summary.sensor_time_s[:, 0])
    flagged = np.flatnonzero(~np.isnan(summary.sensor_time_s[:, 0])) + 1
    np.testing.assert_array_equal(flagged, [4, 15])
    # the observer told each faulty element: the second of zone 4, the first of zone 15
    np.testing.assert_array_equal(result.element_out[..., 0], summary.element_out[:, 0])
    assert summary.element_out[3, 0] == 2 and summary.element_out[14, 0] == 1
    assert np.count_nonzero(summary.element_out) == 2


def test_cosimulation_equals_in_process_loop_through_the_safe_mode_and_its_reset(fmus):
    """A half's insulation lost at 50 h, the other half's at 52 h: the supervisor has the
    shares learnt anew for the first, and latches its safe mode when the second steps
    the blankets again within the watch, in the controller FMU at the samples the
    in-process loop does, with the same commands (every heater off from then); an
    operator's reset (the ``supervisor_reset`` input over one step at 54 h) hands the
    heaters back in both at the same sample."""
    faults = parse_faults(["loss_lower:7@50h", "loss_upper:7@52h"])
    cp = controller_preset("robust")
    hours, resets = 55.0, (54 * 3600.0,)
    result = run_cosimulation(fmus, duration_s=hours * 3600.0, dt_s=60.0,
                              controller_parameters=controller_fmu_parameters(cp),
                              faults=faults, record_every=1, supervisor_resets_s=resets)
    p, profile = preset()
    summary, traj = simulate(p, profile, cp, duration_s=hours * 3600.0, dt_s=60.0,
                             record_every=1, supervisor_resets_s=resets,
                             **to_core(faults, 60.0))
    latched, held = simulate(p, profile, cp, duration_s=hours * 3600.0, dt_s=60.0,
                             record_every=1, **to_core(faults, 60.0))
    assert 50 * 3600.0 < latched.relearnt_time_s[0] < 51 * 3600.0
    assert 52 * 3600.0 < latched.safe_time_s[0] < resets[0]
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1],
                                  traj.heater_command[:-1, :, 0])
    np.testing.assert_array_equal(result.safe_time_s, summary.safe_time_s)
    np.testing.assert_array_equal(result.relearnt_time_s, summary.relearnt_time_s)
    # the same run up to the reset, every heater off from the safe mode; after the reset
    # the cascade heats again
    reset, safe = 54 * 60, int(latched.safe_time_s[0] // 60) + 1
    np.testing.assert_array_equal(traj.heater_command[:reset], held.heater_command[:reset])
    assert not held.heater_command[safe:].any() and traj.heater_command[reset:].any()
