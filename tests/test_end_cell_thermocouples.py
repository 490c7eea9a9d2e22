"""The hardware option of thermocouples on the four end cells (issue 23):
``ControllerParameters.end_cell_thermocouples``, the plant's ``T_end`` outputs and the
controller's ``T_end`` inputs, the campaign key ``end_cell_thermocouples``.

The in-process loop, the compiled kernel and the FMU co-simulation agree with the option
on; the controller's end cells are then the plant's true end-cell temperatures; the
option changes what the controller does; the campaign key is parsed, refused when not a
bool and part of a store's definition.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from orchestration.campaign import report
from orchestration.campaign.definition import CampaignError, load_campaign
from orchestration.campaign.store import Store
from turbineshell.batch import simulate_batch
from turbineshell.core import preset, sample
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import CascadedController, controller_preset
from turbineshell.core.controller import law as controller_law
from turbineshell.core.parameters import PlantConditions
from turbineshell.core.sample import (
    END_CELLS_MEASURED,
    END_CELLS_NEIGHBOURS,
    END_CELLS_OBSERVER,
)
from turbineshell.core.thermal import StateLayout
from turbineshell.faults import compile_schedule, parse_faults, to_core
from turbineshell.scenarios import variability

HOURS = 12.0
DT_S = 60.0


def _controllers(params):
    """The option on the robust controller (with its observer) and without an observer
    (the robust design with its thermocouple check off)."""
    robust = controller_preset("robust", params)
    return {"robust": replace(robust, end_cell_thermocouples=True),
            "no observer": replace(robust, sensor_check=False, end_cell_thermocouples=True)}


# ------------------------------------------------------------------ the parameter and rule
def test_the_end_cells_come_from_the_thermocouples_first():
    """Thermocouples beat the inference, with or without the observer; without either
    the end cells are their neighbours (the default is unchanged)."""
    params, _ = preset()
    robust = controller_preset("robust", params)
    assert robust.end_cell_thermocouples is False
    assert robust.end_cell_source == END_CELLS_OBSERVER and robust.uses_end_cells
    for cp in (replace(robust, end_cell_thermocouples=True),
               replace(robust, end_cell_thermocouples=True, sensor_check=False),
               replace(robust, end_cell_thermocouples=True, end_cell_inference=False),
               replace(controller_preset("paper", params), end_cell_thermocouples=True)):
        assert cp.end_cell_source == END_CELLS_MEASURED and cp.uses_end_cells
    paper = controller_preset("paper", params)
    assert paper.end_cell_source == END_CELLS_NEIGHBOURS and not paper.uses_end_cells
    with pytest.raises(ValueError, match="end_cell_thermocouples = 'yes' must be a bool"):
        replace(robust, end_cell_thermocouples="yes")


def test_the_rule_takes_the_readings_or_the_estimate():
    """``sample.end_cells`` on one run's vectors and on arrays with a runs axis."""
    states = StateLayout(10).end_cells
    estimate = np.arange(100.0, 150.0)
    measured = np.array([1.0, 2.0, 3.0, 4.0])
    for source, expected in ((END_CELLS_MEASURED, measured),
                             (END_CELLS_OBSERVER, estimate[states]),
                             (END_CELLS_NEIGHBOURS, np.full(4, -7.0))):
        ends = np.full(4, -7.0)
        sample.end_cells(ends, measured, estimate, states, source)
        np.testing.assert_array_equal(ends, expected)
    ends = np.zeros((4, 3))
    sample.end_cells(ends, measured[:, None] * [1.0, 10.0, 100.0], None, states,
                     END_CELLS_MEASURED)
    np.testing.assert_array_equal(ends[:, 2], 100.0 * measured)


def test_the_controller_needs_the_readings():
    params, _ = preset()
    cp = _controllers(params)["robust"]
    ctrl = CascadedController(cp)
    zones = np.full((20, 1), 600.0)
    with pytest.raises(ValueError, match="t_end_K"):
        ctrl.execute(zones, correction_K=np.zeros((10, 1)), t_blanket_K=zones, time_s=0.0)
    ctrl.execute(zones, correction_K=np.zeros((10, 1)), t_blanket_K=zones,
                 t_end_K=np.full((4, 1), 590.0), time_s=0.0)
    assert ctrl.heater_on.shape == (20, 1)


# ---------------------------------------------------------- (b) the oracle: the true plant
@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("name", ["robust", "no observer"])
def test_the_controllers_end_cells_are_the_true_end_cell_temperatures(monkeypatch, name,
                                                                      shared):
    """Every sample's ``ends_K`` is the plant's recorded state at nodes 0 and 11 of each
    half at that instant (the trajectory's shell temperatures, not the loop's own
    accessor), in both of the loop's plant layouts (one system shared by the runs, and
    one per run)."""
    params, profile = preset()
    cp = _controllers(params)[name]
    seen = []
    original = controller_law.controller_sample

    def spy(state, used, basis, blanket, drawing, flagged, blamed, unread, safe, control,
            ends, *rest):
        seen.append(list(ends))
        return original(state, used, basis, blanket, drawing, flagged, blamed, unread, safe,
                        control, ends, *rest)

    monkeypatch.setattr(controller_law, "controller_sample", spy)
    base = PlantConditions(n_zones=params.n_zones, loss_lower_factor=6.0)
    conditions = [base, base] if shared else [base, replace(
        variability(7, 2), loss_lower_factor=6.0)]
    _, traj = simulate(params, profile, cp, conditions, duration_s=3 * 3600.0, dt_s=DT_S,
                       record_every=1)
    runs, samples = 2, int(3 * 3600.0 / cp.sample_period_s)
    assert len(seen) == runs * samples
    nn = params.n_zones_per_half + 2
    true = traj.shell_K[:samples][:, [0, nn - 1, nn, 2 * nn - 1]]  # (samples, 4, runs)
    got = np.array(seen).reshape(samples, runs, 4).transpose(0, 2, 1)
    np.testing.assert_array_equal(got, true)
    # the end cells cool unlike their heated neighbours: the readings are not the zones'
    assert np.abs(true[:, 0] - traj.shell_K[:samples, 1]).max() > 1.0


# --------------------------------------------------- (a) the kernel equals the in-process loop
@pytest.mark.parametrize("specs", [["loss_lower:6"], ["failed:14,15,16,17"]])
@pytest.mark.parametrize("name", ["robust", "no observer"])
def test_the_kernel_equals_the_in_process_loop(name, specs):
    """Identical heater switching, temperatures within 1e-9 K, the same metrics, with the
    end cells measured; and the switching differs from the end cells taken equal to their
    neighbours (the readings are used)."""
    params, profile = preset()
    cp = _controllers(params)[name]
    schedule = compile_schedule(parse_faults(specs), DT_S, params.n_zones)
    base = PlantConditions(n_zones=params.n_zones)
    ref, traj = simulate(params, profile, cp, base, duration_s=HOURS * 3600.0, dt_s=DT_S,
                         faults=schedule, record_every=1)
    got, rec = simulate_batch(params, profile, cp, [base], duration_s=HOURS * 3600.0,
                              dt_s=DT_S, faults=[schedule], record=True)
    np.testing.assert_array_equal(rec.heater_command, traj.heater_command[:-1])
    shell = traj.shell_K.shape[1]
    np.testing.assert_allclose(rec.temperatures_K[:, :shell], traj.shell_K, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.relay_operations, ref.relay_operations)
    for metric in ("mid_max_m", "mid_min_m", "abs_max_m"):
        np.testing.assert_allclose(getattr(got, metric), getattr(ref, metric), rtol=1e-9,
                                   atol=1e-15)
    np.testing.assert_allclose(got.heater_energy_J, ref.heater_energy_J, rtol=1e-12)
    assert got.relay_operations.sum() > 0
    # the end cells equal to their neighbours instead: other switching
    _, rec_off = simulate_batch(params, profile, replace(
        cp, end_cell_thermocouples=False, end_cell_inference=False), [base],
        duration_s=HOURS * 3600.0, dt_s=DT_S, faults=[schedule], record=True)
    assert not np.array_equal(rec_off.heater_command, rec.heater_command)


# ------------------------------------------------------- (c) the FMUs equal the in-process loop
@pytest.mark.slow
def test_the_fmu_cosimulation_equals_the_in_process_loop():
    """Through the built FMUs under fmpy (the plant's T_end outputs wired to the
    controller's T_end inputs, its end_cell_thermocouples parameter set): the same heater
    switching, temperatures within 1e-9 K and deflections within 1e-15 m as the
    in-process loop, lower losses x6, 6 h; and the switching differs from the
    unmeasured end cells' (the FMU reads them)."""
    from orchestration.case.study import controller_fmu_parameters
    from orchestration.cosim.master import run_cosimulation
    from orchestration.interop.fmus import ensure_built

    params, profile = preset()
    cp = _controllers(params)["robust"]
    assert controller_fmu_parameters(cp)["end_cell_thermocouples"] is True
    faults = parse_faults(["loss_lower:6"])
    hours = 6.0
    result = run_cosimulation(ensure_built(), duration_s=hours * 3600.0, dt_s=DT_S,
                              controller_parameters=controller_fmu_parameters(cp),
                              faults=faults, record_every=1)
    summary, traj = simulate(params, profile, cp, duration_s=hours * 3600.0, dt_s=DT_S,
                             record_every=1, **to_core(faults, DT_S))
    switched = traj.heater_command[:, :, 0]
    assert switched[:-1].any()
    np.testing.assert_array_equal(result.heater_command[..., 0][:-1], switched[:-1])
    np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.deflection_m[..., 0], traj.deflection_m[:, :, 0], rtol=0,
                               atol=1e-15)
    np.testing.assert_array_equal(result.relay_operations[..., 0], summary.relay_operations[:, 0])
    _, unmeasured = simulate(params, profile, replace(cp, end_cell_thermocouples=False),
                             duration_s=hours * 3600.0, dt_s=DT_S, record_every=1,
                             **to_core(faults, DT_S))
    assert not np.array_equal(unmeasured.heater_command[:-1, :, 0], switched[:-1])


# -------------------------------------------------------------------- (d) the campaign key
def _toml(path, head: str) -> str:
    path.write_text(f"[campaign]\nname = \"ends\"\nduration_h = 1\n{head}\n"
                    "[[row]]\nname = \"loss\"\nkind = \"loss_lower\"\nfactor = 6.0\n")
    return path


def test_the_campaign_key_is_parsed_and_applied(tmp_path):
    params, _ = preset()
    on = load_campaign(_toml(tmp_path / "on.toml", "end_cell_thermocouples = true"))
    off = load_campaign(_toml(tmp_path / "off.toml", "end_cell_thermocouples = false"))
    default = load_campaign(_toml(tmp_path / "default.toml", ""))
    assert on.end_cell_thermocouples and not off.end_cell_thermocouples
    assert not default.end_cell_thermocouples
    assert on.controller_parameters(params).end_cell_thermocouples is True
    assert default.controller_parameters(params) == controller_preset("robust", params)
    assert '"end_cell_thermocouples": true' in on.to_json()
    # a store written before the option (or with it off) keeps its definition
    assert "end_cell_thermocouples" not in default.to_json()
    assert off.to_json() == default.to_json()
    # the report's controller line names the option
    assert report._controller_label(json.loads(on.to_json())) == \
        "`robust`, isolation contactors, end-cell thermocouples"
    assert report._controller_label(json.loads(off.to_json())) == \
        "`robust`, isolation contactors"
    # the command line's --end-cell-thermocouples overrides the file's
    assert load_campaign(_toml(tmp_path / "cli.toml", ""),
                         end_cell_thermocouples=True).end_cell_thermocouples


def test_the_run_command_takes_the_hardware_option():
    from orchestration.campaign.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["run", "campaigns/paper.toml", "--end-cell-thermocouples"])
    assert args.end_cell_thermocouples is True
    assert parser.parse_args(["run", "campaigns/paper.toml"]).end_cell_thermocouples is None


@pytest.mark.parametrize("value, shown", [('"true"', "'true'"), ("1", "1"), ("0", "0"),
                                          ('"yes"', "'yes'")])
def test_the_campaign_key_must_be_a_bool(tmp_path, value, shown):
    """Refused naming the key, the value given and the allowed forms."""
    path = _toml(tmp_path / "bad.toml", f"end_cell_thermocouples = {value}")
    with pytest.raises(CampaignError) as err:
        load_campaign(path)
    assert f"end_cell_thermocouples = {shown} must be a TOML bool: true or false" \
        in str(err.value)


def test_an_unknown_key_names_the_allowed_ones(tmp_path):
    path = _toml(tmp_path / "typo.toml", "end_cell_thermocouple = true")
    with pytest.raises(CampaignError, match=r"unknown \[campaign\] keys "
                       r"\['end_cell_thermocouple'\].*'end_cell_thermocouples'"):
        load_campaign(path)


def test_a_store_of_one_setting_refuses_the_other(tmp_path):
    on = load_campaign(_toml(tmp_path / "on.toml", "end_cell_thermocouples = true"))
    off = load_campaign(_toml(tmp_path / "off.toml", ""))
    for first, second in ((on, off), (off, on)):
        store = Store(tmp_path / f"{first.end_cell_thermocouples}.sqlite")
        try:
            store.bind(first, 1.0)
            store.bind(first, 1.0)  # the same definition resumes
            with pytest.raises(CampaignError, match="different campaign definition"):
                store.bind(second, 1.0)
        finally:
            store.close()
