"""The closed loop in libcosim (OSP-IS configuration and scenario) against the fmpy master.

libcosim's fixed-step algorithm is Jacobi; ``run_cosimulation(scheme="jacobi")``
reproduces its exchange exactly; against the default Gauss-Seidel master the
estimate reaching the controller and the commands reaching the plant are one
step late.

libcosim passes outputs between the FMUs while they are all in Initialization
Mode, so the loop initialises only if the plant reports its initial state
there (FMUs built before the glue computed it at enterInitializationMode
reported 0 K, which the estimator and the controller refuse; see
``systems/README.md``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from fmpy import read_model_description
from libcosimpy._internal import get_last_error_message
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimSlave import CosimLocalSlave

from orchestration.case.baseline import uncontrolled_baseline
from orchestration.case.study import controller_fmu_parameters
from orchestration.cosim.master import SimulationError, run_cosimulation
from orchestration.interop.fmus import ensure_built
from orchestration.interop.ssp import (
    OSP_CONFIG,
    PAPER_CONTROLLER_SCENARIO,
    SENSOR_SCENARIOS,
    STUCK_ON_7_SCENARIO,
    LibcosimError,
    check_scenario,
    closed_loop_connections,
    default_fmus,
    osp_config_for,
    osp_connections,
    osp_sources,
    paper_controller_scenario,
    plant_initial_outputs,
    quiet_libcosim,
    run_osp,
    sensor_fault_scenario,
)
from turbineshell.core.controller import controller_preset
from turbineshell.faults import onset_step, parse_faults

DT_S = 60.0
N_STEPS = 18000  # 300 h
ZONE_7 = 6


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.mark.slow
def test_osp_config_wires_the_loop_like_the_master():
    """Every VariableConnection of the shipped configuration is one of the master's, in order.

    Sources are relative to the file and resolve to the built FMUs; each
    connection goes from an output to an input of the same type; base step 60 s.
    """
    expected = [(c.start_element, c.start_connector, c.end_element, c.end_connector)
                for c in closed_loop_connections()]
    # 4 end cells, 20 second elements of duplex thermocouples
    assert osp_connections() == expected and len(expected) == 154
    assert osp_sources() == {k: v.resolve() for k, v in default_fmus().items()}
    text = OSP_CONFIG.read_text()
    assert 'source="../../build/fmus/' in text and "<BaseStepSize>60.0</BaseStepSize>" in text
    md = {name: {v.name: v for v in read_model_description(str(path)).modelVariables}
          for name, path in default_fmus().items()}
    for c in closed_loop_connections():
        out, inp = md[c.start_element][c.start_connector], md[c.end_element][c.end_connector]
        assert (out.causality, inp.causality) == ("output", "input"), c
        assert out.type == inp.type == c.type, c
        assert (out.unit if out.type == "Real" else None) == (
            inp.unit if inp.type == "Real" else None), c


def test_scenario_is_the_masters_stuck_on_7_at_50h():
    """The scenario overrides the plant's Boolean heater_cmd_7 to true from the fault's onset.

    Its ``end`` is not before 300 h: once the last event has run and ``end`` has
    passed (or without ``end``), libcosim removes the scenario's overrides.
    """
    scenario = json.loads(STUCK_ON_7_SCENARIO.read_text())
    (event,) = scenario["events"]
    (override,) = parse_faults(["stuck_on:7@50h"])[0].overrides()
    assert (event["model"], event["variable"], event["action"]) == ("plant", override.variable,
                                                                    "override")
    assert event["value"] is True and override.value is True
    assert event["time"] == override.onset_s == 50 * 3600.0
    assert onset_step(event["time"], DT_S) == 3000
    assert scenario["end"] >= N_STEPS * DT_S


@pytest.mark.slow
def test_libcosim_loads_the_config_and_checks_scenarios(fmus, tmp_path):
    """libcosim resolves the relative sources and loads the scenario; bad scenarios are refused.

    A scenario naming a variable the model lacks kills the process in
    libcosimpy 0.0.6, as a rule (checked in a subprocess), so :func:`check_scenario`
    rejects it before libcosim sees it; an unknown action is refused by libcosim.
    With the FMUs elsewhere a copy of the configuration with absolute sources loads.
    """
    quiet_libcosim()
    execution = CosimExecution.from_osp_config_file(str(OSP_CONFIG))
    names = {info.name.decode(): info.index for info in execution.slave_infos()}
    assert set(names) == {"plant", "estimator", "controller"}
    variables = {n: [v.name.decode() for v in execution.slave_variables(i)]
                 for n, i in names.items()}
    check_scenario(STUCK_ON_7_SCENARIO, variables)
    manager = CosimManipulator.create_scenario_manager()
    execution.add_manipulator(manager)
    assert execution.load_scenario(manager, str(STUCK_ON_7_SCENARIO))

    event = {"time": 60.0, "model": "plant", "variable": "heater_cmd_77", "action": "override",
             "value": True}
    typo = tmp_path / "typo.json"
    typo.write_text(json.dumps({"events": [event]}))
    with pytest.raises(LibcosimError, match="simulator 'plant' has no variable 'heater_cmd_77'"):
        check_scenario(typo, variables)
    bad_action = tmp_path / "action.json"
    bad_action.write_text(json.dumps({"events": [event | {"variable": "heater_cmd_7",
                                                          "action": "overide"}]}))
    manager2 = CosimManipulator.create_scenario_manager()
    execution.add_manipulator(manager2)
    assert not execution.load_scenario(manager2, str(bad_action))
    assert "unrecognized modifier kind: overide" in get_last_error_message()

    crash = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimManipulator import CosimManipulator
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        log_output_level(CosimLogLevel.ERROR)
        ex = CosimExecution.from_osp_config_file({str(OSP_CONFIG)!r})
        m = CosimManipulator.create_scenario_manager()
        ex.add_manipulator(m)
        print("loaded", ex.load_scenario(m, {str(typo)!r}), flush=True)
        """)], capture_output=True, text=True, timeout=120,
        env=os.environ | {"TMPDIR": str(tmp_path)})  # the aborted libcosim leaves its FMU copies
    # undefined behaviour inside load_scenario: in 20 runs, 17 SIGABRT ("free(): invalid
    # pointer"), 2 SIGSEGV, once a clean False; never a loaded scenario
    killed = crash.returncode in (-signal.SIGABRT, -signal.SIGSEGV) and not crash.stdout
    assert killed or (crash.returncode == 0 and crash.stdout.split() == ["loaded", "False"]), crash

    # FMUs elsewhere (TURBINESHELL_FMU_DIR): a copy of the configuration with absolute sources
    assert osp_config_for(fmus) == OSP_CONFIG
    moved = {}
    for element, path in default_fmus().items():
        moved[element] = tmp_path / "elsewhere" / path.name
        moved[element].parent.mkdir(exist_ok=True)
        shutil.copy2(path, moved[element])
    copy = osp_config_for(moved, out_dir=tmp_path)
    assert osp_sources(copy) == moved and osp_connections(copy) == osp_connections()
    assert CosimExecution.from_osp_config_file(str(copy)).num_slaves() == 3


@pytest.mark.slow
def test_plant_reports_its_initial_state_in_initialization_mode(fmus):
    """The plant's zone temperatures in Initialization Mode are its initial state.

    libcosim hands them to the estimator and the controller before they leave
    initialisation; they equal what the fmpy master reads after
    ``fmi2ExitInitializationMode`` and libcosim's step-0 sample.
    """
    t0 = plant_initial_outputs(fmus["plant"])
    master = run_cosimulation(fmus, duration_s=DT_S, dt_s=DT_S)
    np.testing.assert_array_equal(t0, master.zone_K[..., 0][0])
    assert np.all((t0 > 200.0) & (t0 < 1500.0))  # the range the estimator and controller accept
    np.testing.assert_array_equal(run_osp(1).zone_K[0], t0)


@pytest.fixture(scope="module")
def stuck_on_7(fmus):
    """300 h in libcosim from the shipped configuration with the stuck-on scenario."""
    return run_osp(N_STEPS, scenarios=[STUCK_ON_7_SCENARIO])


@pytest.mark.slow
def test_libcosim_300h_stuck_on_7_equals_the_jacobi_master(fmus, stuck_on_7):
    """Same switching at every step and identical temperatures (tolerance 0 K, measured 0 K).

    Same FMU binaries, same inputs in the same order: nothing is left to differ,
    so the comparison is exact (bitwise).
    """
    lc = stuck_on_7
    ref = run_cosimulation(fmus, duration_s=N_STEPS * DT_S, dt_s=DT_S, record_every=1,
                           faults=parse_faults(["stuck_on:7@50h"]), scheme="jacobi")
    assert lc.heater_command[:-1].any() and not lc.heater_command[:-1].all()
    np.testing.assert_array_equal(lc.plant_input[:-1], ref.heater_on[..., 0][:-1])
    np.testing.assert_array_equal(lc.heater_command[:-1], ref.heater_command[..., 0][:-1])
    np.testing.assert_array_equal(lc.shell_K, ref.shell_K[..., 0])
    np.testing.assert_array_equal(lc.power_W, ref.power_W[..., 0])
    # the scenario: zone 7 forced on from 50 h (step 3000), the controller not told
    assert lc.plant_input[3000:-1, ZONE_7].all() and not lc.plant_input[:3000, ZONE_7].all()
    assert not lc.heater_command[3000:-1, ZONE_7].all()


@pytest.mark.slow
def test_libcosim_against_the_gauss_seidel_master_is_the_one_step_delay(fmus, stuck_on_7):
    """libcosim's plant steps on the controller's previous command; measured bounds hold.

    In libcosim the plant's input over step k+1 is the command the controller
    returned from step k (zone 7 from 50 h excepted: forced on, then isolated); in
    the Gauss-Seidel master it is the command of the same step. The default
    (robust) controller learns that latency from the power feedback and compensates
    it (docs/controller.md, Exchange order). Measured over 300 h on d11 with the
    station loop at 100 K/mm (docs/controller-design.md, stage 4): mid-span
    peak-to-peak 12.5 % against 12.6 %; zone temperatures within 9.6 K until the
    fault at 50 h, within 41.8 K after it (zone 17, from about 100 h: with zone 7
    isolated its partner carries the station's differential, and the two exchanges
    settle the levels of stations 7 and 8 differently while the deflection agrees);
    both latch zone 7 as stuck closed at 50.017 h. Asserted: the peak-to-peak within
    10 % of the master's (issue 23's requirement), the zone temperatures within 12 K
    before the fault and 50 K over the run. (The design before the compensation:
    56.4 % against 22.1 %, 89.9 K.)
    """
    lc = stuck_on_7
    gs = run_cosimulation(fmus, duration_s=N_STEPS * DT_S, dt_s=DT_S, record_every=1,
                          faults=parse_faults(["stuck_on:7@50h"]))
    isolated = gs.isolate[..., 0][:, ZONE_7]
    delayed = lc.heater_command[:-2].copy()
    delayed[3000 - 1:, ZONE_7] = True
    # zone 7's input is forced on from 50 h; the rest is the delayed command
    others = np.arange(20) != ZONE_7
    np.testing.assert_array_equal(lc.plant_input[1:-1, others], delayed[:, others])
    assert not lc.plant_input[0].any()  # the controller's output after initialisation
    # Gauss-Seidel: the plant steps on the command of the same step (before the fault)
    np.testing.assert_array_equal(gs.heater_on[..., 0][:3000], gs.heater_command[..., 0][:3000])
    assert gs.heater_command[..., 0][:3000].any()
    assert (lc.plant_input[:-1] != gs.heater_on[..., 0][:-1]).any()
    assert gs.fault_kind[ZONE_7, 0] == 2
    assert gs.fault_time_s[ZONE_7, 0] == pytest.approx(180060.0)
    assert isolated[3001:].all() and not isolated[:3001].any()

    peak = uncontrolled_baseline(DT_S, N_STEPS * DT_S).peak_m
    mid_lc, mid_gs = lc.deflection_m()[:, -1], gs.deflection_m[..., 0][:, -1]
    ppk_lc = 100 * (mid_lc.max() - mid_lc.min()) / peak
    ppk_gs = 100 * (mid_gs.max() - mid_gs.min()) / peak
    assert abs(ppk_lc - ppk_gs) <= 0.10 * ppk_gs, (ppk_lc, ppk_gs)
    gap = np.abs(lc.zone_K - gs.zone_K[..., 0])
    assert gap[:3000].max() <= 12.0
    assert gap.max() <= 50.0


@pytest.mark.slow
def test_paper_controller_scenario_is_generated_and_selects_the_paper(fmus, stuck_on_7):
    """systems/osp/scenarios/paper_controller.json is what paper_controller_scenario()
    writes; loaded with the stuck-relay scenario, libcosim runs the paper's controller:
    bitwise the Jacobi master with the paper's parameters, and against the Gauss-Seidel
    master the one-step delay costs what it cost before the robust default (measured
    on d11: 1015.6 % against 1006.7 %, zone temperatures within 8.28 K; asserted: 1.5 %
    of the master's peak-to-peak and 12 K). Nothing is isolated."""
    assert json.loads(PAPER_CONTROLLER_SCENARIO.read_text()) == paper_controller_scenario()
    paper = controller_fmu_parameters(controller_preset("paper"))
    lc = run_osp(N_STEPS, scenarios=[STUCK_ON_7_SCENARIO, PAPER_CONTROLLER_SCENARIO])
    kwargs = dict(duration_s=N_STEPS * DT_S, dt_s=DT_S, record_every=1,
                  faults=parse_faults(["stuck_on:7@50h"]), controller_parameters=paper)
    jacobi = run_cosimulation(fmus, scheme="jacobi", **kwargs)
    np.testing.assert_array_equal(lc.heater_command[:-1], jacobi.heater_command[..., 0][:-1])
    np.testing.assert_array_equal(lc.shell_K, jacobi.shell_K[..., 0])
    assert not jacobi.isolate[..., 0].any() and not jacobi.fault_kind[..., 0].any()
    gs = run_cosimulation(fmus, **kwargs)
    peak = uncontrolled_baseline(DT_S, N_STEPS * DT_S).peak_m
    ppk_lc = 100 * np.ptp(lc.deflection_m()[:, -1]) / peak
    ppk_gs = 100 * np.ptp(gs.deflection_m[..., 0][:, -1]) / peak
    assert ppk_lc > 500.0  # the paper's controller cannot hold a stuck relay: not robust
    assert abs(ppk_lc - ppk_gs) <= 0.015 * ppk_gs, (ppk_lc, ppk_gs)
    assert np.abs(lc.zone_K - gs.zone_K[..., 0]).max() <= 12.0
    robust = stuck_on_7  # the same configuration without the scenario: robust defaults
    assert not np.array_equal(robust.heater_command, lc.heater_command)


@pytest.mark.slow
def test_jacobi_master_delays_the_controller_and_the_plant_by_one_step(fmus):
    """The master's ``scheme="jacobi"``: the exchange libcosim makes, checked without libcosim.

    The plant's input over step k+1 is the controller's command from step k
    (overrides applied), over step 0 the controller's output after
    initialisation (all off); the controller's step-0 view is the same as in
    Gauss-Seidel (initial temperatures and their estimate), so its first
    command is too. Gauss-Seidel stays the default, and unknown schemes are refused.
    """
    faults = parse_faults(["stuck_on:7@2h"])
    run = {"duration_s": 6 * 3600.0, "dt_s": DT_S, "record_every": 1, "faults": faults}
    jac = run_cosimulation(fmus, scheme="jacobi", **run)
    gs = run_cosimulation(fmus, **run)
    gs2 = run_cosimulation(fmus, scheme="gauss-seidel", **run)
    delayed = jac.heater_command[..., 0][:-2].copy()
    delayed[120 - 1:, ZONE_7] = True
    np.testing.assert_array_equal(jac.heater_on[..., 0][1:-1], delayed)
    assert not jac.heater_on[..., 0][0].any()
    np.testing.assert_array_equal(jac.heater_command[..., 0][0], gs.heater_command[..., 0][0])
    np.testing.assert_array_equal(jac.deflection_estimate_m[0], gs.deflection_estimate_m[0])
    others = np.arange(20) != ZONE_7
    np.testing.assert_array_equal(gs.heater_on[:-1, others], gs.heater_command[:-1, others])
    assert not np.array_equal(jac.shell_K[..., 0], gs.shell_K[..., 0])
    np.testing.assert_array_equal(gs2.shell_K[..., 0], gs.shell_K[..., 0])
    with pytest.raises(SimulationError, match="unknown exchange scheme 'seidel'"):
        run_cosimulation(fmus, scheme="seidel", **run)


@pytest.mark.slow
def test_bad_temperature_input_fails_the_step_cleanly(fmus, tmp_path, capfd):
    """0 K (scenario) or NaN (override) into the estimator: step() False, process intact.

    The estimator alone in libcosim (it initialises on its own start values):
    the step that gets the bad value returns False without advancing the time,
    ``get_last_error_message()`` names the FMU and its log the value; the
    failed execution refuses further steps at once and is destroyed normally.
    """
    quiet_libcosim()
    path = str(fmus["deflection"])
    execution = CosimExecution.from_step_size(int(DT_S * 1e9))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="estimator"))
    scenario = {"events": [{"time": 3600.0, "model": "estimator", "variable": "T_upper_3",
                            "action": "override", "value": 0.0}], "end": 7200.0}
    file = tmp_path / "zero_kelvin.json"
    file.write_text(json.dumps(scenario))
    manager = CosimManipulator.create_scenario_manager()
    execution.add_manipulator(manager)
    assert execution.load_scenario(manager, str(file))
    assert not execution.step(120)
    assert execution.status().current_time == int(3600 * 1e9)  # steps 0..59 done, 60 refused
    assert get_last_error_message().strip() == "Simulation error: estimator: Step not complete"
    assert not execution.step(1)
    del execution, manager

    execution = CosimExecution.from_step_size(int(DT_S * 1e9))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="estimator2"))
    override = CosimManipulator.create_override()
    execution.add_manipulator(override)
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    assert execution.step(10)
    assert override.slave_real_values(index, [refs["T_lower_5"]], [math.nan])
    assert not execution.step(10)
    assert execution.status().current_time == int(600 * 1e9)
    assert "estimator2: Step not complete" in get_last_error_message()
    del execution, override
    log = "".join(capfd.readouterr())  # libcosim logs to stdout
    assert "input 'T_upper_3' = 0 is invalid: allowed range [200, 1500]" in log
    assert "input 'T_lower_5' = nan is invalid: allowed range [200, 1500]" in log


@pytest.mark.slow
@pytest.mark.parametrize("spec", sorted(SENSOR_SCENARIOS))
def test_a_thermocouple_fault_scenario_equals_the_jacobi_master(fmus, spec):
    """The shipped scenario (what `ssp scenarios` writes) modifies what the estimator and
    the controller read, as the master does: 60 h, the fault from 50 h, every command and
    temperature bit for bit, and the controller flags the same thermocouple at the same
    time in both."""
    path = SENSOR_SCENARIOS[spec]
    assert json.loads(path.read_text()) == sensor_fault_scenario(spec)
    zone = parse_faults([spec])[0].zones[0]
    n = 3600
    lc = run_osp(n, scenarios=[path], read_back=[("controller", f"tc_fault_time_{zone}")])
    ref = run_cosimulation(fmus, duration_s=n * DT_S, dt_s=DT_S, record_every=1,
                           faults=parse_faults([spec]), scheme="jacobi")
    np.testing.assert_array_equal(lc.heater_command[:-1], ref.heater_command[..., 0][:-1])
    np.testing.assert_array_equal(lc.shell_K, ref.shell_K[..., 0])
    flagged = np.flatnonzero(ref.sensor_time_s[:, 0] >= 0) + 1
    assert flagged.tolist() == [zone]
    assert lc.values[("controller", f"tc_fault_time_{zone}")] == ref.sensor_time_s[zone - 1, 0]
    assert ref.sensor_time_s[zone - 1, 0] == 180000.0


@pytest.mark.parametrize("spec", ["tc_stuck:7@50h", "tc_drift:7:1@50h"])
def test_thermocouple_faults_libcosim_cannot_express_are_refused(spec):
    with pytest.raises(LibcosimError, match="not freeze or ramp"):
        sensor_fault_scenario(spec)
