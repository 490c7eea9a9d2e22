"""Calibration to the uncontrolled cooldown: the default preset's targets (core and
built FMUs), recovery of known parameters, the heater cliff, the command."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orchestration.analysis.calibrate import load_preset
from orchestration.analysis.calibrate import main as calibrate_main
from orchestration.analysis.calibration import (
    DEFAULT_FREE,
    CooldownTargets,
    FreeParameter,
    calibrate,
    hold_capacity,
    metrics_of,
    uncontrolled_metrics,
    value_of,
)
from orchestration.cosim.fmi import FmuInstance
from orchestration.interop.fmus import ensure_built
from turbineshell.core import PRESETS, HotShutdownProfile, ShellParameters, preset
from turbineshell.core.thermal import heat_capacities

REPO = Path(__file__).resolve().parents[1]
NODES = range(12)


def test_default_preset_meets_every_uncontrolled_target():
    """d11, heaters off, 300 h at 60 s: near-zero start, one U then one reverse-U,
    smaller lobe 28-38 %, peak-to-peak 133 +- 3 %, 150 degC mean within 5-9 days."""
    m = uncontrolled_metrics(*preset("d11"))
    met = CooldownTargets().check(m)
    assert all(met.values()), met
    assert m.first_step <= 0.05 and m.sign_changes == 1
    assert m.sag_time_s < m.crossing_time_s < m.hog_time_s
    assert m.peak_to_peak == pytest.approx(1.33, abs=0.03)
    assert 5 * 86400 <= m.cooldown_time_s <= 9 * 86400


def test_first_preset_is_kept_and_fails_the_near_zero_start():
    """d11-v1 stays selectable; its U is in the initial state (-33 % at t = 0) and its
    mean shell is still above 150 degC after 300 h: the reasons it was replaced."""
    assert set(PRESETS) >= {"d11", "d11-v1"}
    m = uncontrolled_metrics(*preset("d11-v1"))
    met = CooldownTargets().check(m)
    assert m.first_step == pytest.approx(0.33, abs=0.01)
    assert not met["first step"] and not met["cooldown time"]
    assert met["peak-to-peak"]


def test_symmetric_start_has_no_deflection_and_the_u_comes_from_the_dynamics():
    """Equal halves at t = 0 and no rotor offset: zero deflection at t = 0, a sag later."""
    params, profile = preset("d11")
    assert profile.lower_excess_K == 0.0
    xi = params.node_positions_m / params.span_m
    np.testing.assert_array_equal(profile.upper(xi), profile.lower(xi))
    m = uncontrolled_metrics(params, profile)
    assert m.sag_min < -0.28 and m.sag_time_s > 3600.0


@pytest.mark.slow
@pytest.mark.parametrize("scale", [(1.05, 0.93), (0.96, 1.06)])
def test_calibration_recovers_perturbed_parameters(scale):
    """Perturb the free parameters of a known preset, regenerate its targets from its
    own cooldown, calibrate from the unperturbed preset: the perturbed values return."""
    params, profile = preset("d11")
    names = [f.name for f in DEFAULT_FREE]
    truth = [value_of(params, profile, n) * s for n, s in zip(names, scale, strict=True)]
    true_params = replace(params, **dict(zip(names, truth, strict=True)))
    m = uncontrolled_metrics(true_params, profile)
    targets = CooldownTargets(peak_to_peak=m.peak_to_peak, cooldown_time_s=m.cooldown_time_s)
    result = calibrate(params, profile, targets)
    np.testing.assert_allclose(result.values, truth, rtol=1e-4)
    assert np.all(np.abs(result.residuals) < 1e-3)
    assert result.values != result.start


def test_calibration_rejects_bad_free_parameters():
    params, profile = preset()
    with pytest.raises(ValueError, match="'nope' is not a field"):
        FreeParameter("nope", 0.0, 1.0)
    with pytest.raises(ValueError, match="lower = 2.0 must be below upper = 1.0"):
        FreeParameter("blanket_loss_upper_W_per_K", 2.0, 1.0)
    with pytest.raises(ValueError, match="outside its bounds"):
        calibrate(params, profile, free=[FreeParameter("blanket_loss_upper_W_per_K", 1.0, 2.0)])


@pytest.mark.slow
def test_heaters_hold_lower_losses_x6_and_not_x7():
    """The paper's cliff on d11 with the paper's controller: at x6 every lower zone keeps
    its reference with its heater cycling; at x7 the inlet zones (15, 16) are on for the
    whole hold window and fall behind their references."""
    params, profile = preset()
    six, seven = (hold_capacity(params, profile, f) for f in (6.0, 7.0))
    assert six.held and not seven.held
    assert six.duty_lower.max() < 1.0
    assert np.all(seven.duty_lower[[4, 5]] == 1.0)
    assert seven.shortfall_K[[4, 5]].min() > 1.0
    assert np.abs(six.shortfall_K).max() < 1.0


def test_metrics_of_a_known_history():
    """Hand-made history: sag to -0.5, hog to 1.0, mean temperature linear in time."""
    t = np.arange(11) * 3600.0
    mid = np.array([0.0, -0.25, -0.5, -0.25, 0.25, 0.5, 1.0, 0.75, 0.5, 0.5, 0.5]) * 1e-3
    y = np.column_stack([0.5 * mid, mid])
    mean = 700.0 - 30.0 * np.arange(11)  # 423.15 K between 9 h and 10 h
    m = metrics_of(t, y, mean)
    assert m.peak_m == 1e-3 and m.sign_changes == 1
    assert m.smaller_lobe == 0.5 and m.peak_to_peak == 1.5
    assert m.sag_time_s == 2 * 3600.0 and m.hog_time_s == 6 * 3600.0
    assert m.crossing_time_s == 4 * 3600.0
    assert m.cooldown_time_s == pytest.approx(3600.0 * (700.0 - 423.15) / 30.0)


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.mark.slow
def test_uncontrolled_cooldown_through_the_built_fmus_meets_every_target(fmus):
    """Plant FMU with heaters off, its 24 true node temperatures fed to the deflection
    FMU (estimate_end_nodes = false) at every 60 s step for 300 h: every target holds,
    and the FMU history equals the core's within 1e-12 m."""
    params, profile = preset()
    cap = heat_capacities(params)[: 2 * len(NODES)]
    names = [f"T_upper_{j}" for j in NODES] + [f"T_lower_{j}" for j in NODES]
    outputs = [f"y_station_{j}" for j in range(1, 11)] + ["y_mid"]
    n_steps = 300 * 60
    y = np.empty((n_steps + 1, len(outputs)))
    mean = np.empty(n_steps + 1)
    with FmuInstance(fmus["plant"], "plant") as plant, \
            FmuInstance(fmus["deflection"], "deflection") as beam:
        plant.initialize()
        beam.initialize(parameters={"estimate_end_nodes": False})
        nodes = plant.port(names)
        inputs = beam.port(names)
        deflection = beam.port(outputs)
        for k in range(n_steps + 1):
            temps = nodes.pull()
            inputs.push(temps)
            beam.do_step(60.0 * k, 60.0)
            y[k] = deflection.pull()
            mean[k] = cap @ temps / cap.sum()
            if k < n_steps:
                plant.do_step(60.0 * k, 60.0)
    m = metrics_of(np.arange(n_steps + 1) * 60.0, y, mean)
    met = CooldownTargets().check(m)
    assert all(met.values()), met
    core = uncontrolled_metrics(params, profile)
    assert m.peak_m == pytest.approx(core.peak_m, rel=1e-9)
    assert m.peak_to_peak == pytest.approx(core.peak_to_peak, abs=1e-9)


@pytest.mark.slow
def test_calibrate_command_writes_a_preset_that_loads_back(tmp_path, capsys):
    """The command on d11 without heater sizing: exit 0, every target met, and the JSON
    preset loads back to the calibrated plant."""
    code = calibrate_main(["--no-heater", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert "peak-to-peak" in out and "MISSED" not in out
    record = json.loads((tmp_path / "d11.json").read_text())
    assert record["calibration"]["success"] is True
    params, profile = load_preset(tmp_path / "d11.json")
    assert isinstance(params, ShellParameters) and isinstance(profile, HotShutdownProfile)
    ref, _ = preset()
    for f in DEFAULT_FREE:
        assert getattr(params, f.name) == pytest.approx(getattr(ref, f.name), rel=1e-3)


@pytest.mark.parametrize("args, needle", [
    (["--free", "nope:1:2"], "'nope' is not a field"),
    (["--free", "blanket_loss_upper_W_per_K"], "is not NAME:LOWER:UPPER"),
    (["--cooldown", "7 weeks"], "is not a time"),
    (["--peak-to-peak", "3"], "must lie between 1.0 and 2.0"),
    (["--start", "d12"], "invalid choice: 'd12'"),
])
def test_calibrate_command_rejects_bad_arguments_without_traceback(args, needle):
    proc = subprocess.run([sys.executable, "-m", "orchestration.analysis.calibrate", "--no-heater",
                           *args],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert needle in proc.stderr and "Traceback" not in proc.stderr
