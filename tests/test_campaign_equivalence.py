"""The campaign's batch engine against the FMU co-simulation, scenario by scenario."""

from __future__ import annotations

import numpy as np
import pytest

from orchestration.case.study import controller_fmu_parameters
from orchestration.cosim.master import run_cosimulation
from orchestration.interop.fmus import ensure_built
from turbineshell.batch import simulate_batch
from turbineshell.core import preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import controller_preset
from turbineshell.faults import plant_fmu_parameters
from turbineshell.scenarios import StudyRow, run_batch, scenario, scenario_key, variability

#: Co-simulates campaign scenarios through the built FMUs.
pytestmark = pytest.mark.slow

HOURS = 12.0


@pytest.mark.parametrize("controller", ["paper", "robust"])
@pytest.mark.parametrize("row, combos", [
    (StudyRow("2 failed", "failed", k=2), [0, 57, 120]),
    (StudyRow("1 stuck on", "stuck_on", k=1), [4, 16]),
    (StudyRow("1 stuck on + 1 stuck off", "stuck_mixed", k=2), [61, 190]),
    (StudyRow("2 air gaps", "airgap", k=2, factor=20.0), [30]),
])
def test_batch_scenarios_equal_fmu_cosimulation(row, combos, controller):
    """Identical heater switching and temperatures within 1e-9 K, each scenario under its
    own variability draw (the one run_batch draws for it), through the FMUs, the in-process
    loop and the compiled kernel; with the robust controller the same latched faults."""
    params, profile = preset()
    cp = controller_preset(controller)
    bases = [variability(seed=11, draw=3, key=scenario_key(row, c)) for c in combos]
    conds, overrides = zip(*(scenario(row, row.combination(c), b)
                             for c, b in zip(combos, bases, strict=True)), strict=True)
    summary, traj = simulate(params, profile, cp, list(conds), duration_s=HOURS * 3600.0,
                             input_override=np.array(overrides).T, record_every=1)
    metrics = run_batch(params, profile, cp, [(row, c, 3) for c in combos], seed=11,
                        duration_s=HOURS * 3600.0)
    kernel = run_batch(params, profile, cp, [(row, c, 3) for c in combos], seed=11,
                       duration_s=HOURS * 3600.0, engine=simulate_batch)
    for name in ("mid_max_m", "mid_min_m"):  # other summation orders: rounding only
        np.testing.assert_allclose(kernel[name], metrics[name], rtol=1e-9, err_msg=name)
    for name in ("relay_operations_total", "flagged_zones", "false_alarms"):
        np.testing.assert_array_equal(kernel[name], metrics[name], err_msg=name)
    np.testing.assert_array_equal(kernel["first_detection_s"], metrics["first_detection_s"])
    assert (metrics["false_alarms"] == 0).all()
    if controller == "robust" and row.kind != "airgap":  # (a failed heater is found only
        assert metrics["flagged_zones"].any()             # once it is commanded on)
    fmus = ensure_built()
    from turbineshell.faults import parse_faults

    for r, (cond, ov) in enumerate(zip(conds, overrides, strict=True)):
        forced = ([f"stuck_on:{z + 1}" for z in np.flatnonzero(ov == 1)]
                  + [f"stuck_off:{z + 1}" for z in np.flatnonzero(ov == 0)])
        result = run_cosimulation(fmus, duration_s=HOURS * 3600.0, dt_s=60.0,
                                  controller_parameters=controller_fmu_parameters(cp),
                                  plant_parameters=plant_fmu_parameters(cond),
                                  faults=parse_faults(forced), record_every=1)
        np.testing.assert_array_equal(result.heater_command[:-1, :, 0],
                                      traj.heater_command[:-1, :, r])
        np.testing.assert_allclose(result.shell_K[..., 0], traj.shell_K[:, :, r], rtol=0, atol=1e-9)
        mid = result.deflection_m[..., 0][:, -1]
        assert mid.max() == pytest.approx(metrics["mid_max_m"][r], rel=1e-9, abs=1e-15)
        assert mid.min() == pytest.approx(metrics["mid_min_m"][r], rel=1e-9, abs=1e-15)
        assert result.relay_operations[..., 0].sum() == metrics["relay_operations_total"][r]
        np.testing.assert_array_equal(result.fault_kind[..., 0], summary.fault_kind[:, r])
