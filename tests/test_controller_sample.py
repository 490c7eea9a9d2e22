"""The controller's sample and the thermocouple check's test, each written once
(:func:`turbineshell.core.rules.controller_sample`, :func:`~turbineshell.core.rules.
observer_test`): the numba-compiled functions the campaign kernel calls, run by run on
one run's arrays, equal the controller and the check that call them as plain Python on
a whole batch, bit for bit, on random states."""

from __future__ import annotations

import numpy as np
import pytest

from turbineshell.batch import _samples
from turbineshell.core import rules
from turbineshell.core.controller import (
    FAULT_NONE,
    FAULT_STUCK,
    MODE_FULL,
    CascadedController,
    controller_preset,
    thermocouple_check,
)

RUNS = 64


def _random_controller(rng, cp):
    """A controller over ``RUNS`` runs in a random state."""
    n = cp.n_zones_per_half
    ctrl = CascadedController(cp, RUNS)
    ctrl.heater_on = rng.random((2 * n, RUNS)) < 0.5
    ctrl.heater_on_before = rng.random((2 * n, RUNS)) < 0.5
    ctrl.fault_kind = rng.choice(np.array([0, 1, 2], np.int8), (2 * n, RUNS),
                                 p=[0.8, 0.1, 0.1])
    ctrl.isolate = ctrl.fault_kind == FAULT_STUCK
    ctrl.cooled_to = 560.0 + 60.0 * rng.random((n, RUNS))
    ctrl.integral_K = rng.uniform(-1.5, 1.5, (n, RUNS)) * cp.integral_limit_K
    return ctrl


def _sample_inputs(rng, cp):
    n = cp.n_zones_per_half
    t_zone = 560.0 + 60.0 * rng.random((2 * n, RUNS))
    t_zone[rng.random(t_zone.shape) < 0.1] = cp.reference_max_K + 5.0  # saturated refs
    blanket = cp.blanket_limit_K + rng.uniform(-20.0, 5.0, (2 * n, RUNS))
    drawing = rng.random((2 * n, RUNS)) < 0.5
    correction = rng.normal(0.0, 10.0, (n, RUNS))
    rate = rng.normal(0.0, 1e-3, (n, RUNS))
    return t_zone, blanket, drawing, correction, rate


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("drawing_known", [True, False])
def test_compiled_sample_equals_the_controller(seed, drawing_known):
    """Each run's compiled ``controller_sample`` equals :meth:`CascadedController.execute`
    over the batch (the references, commands, latched faults and their times, contactors,
    running minima, base references and integrals), and so does the plain-Python
    function called run by run on scalars."""
    rng = np.random.default_rng(seed)
    cp = controller_preset("robust", sensor_check=False)
    assert cp.mode == MODE_FULL and cp.has_integral and cp.accommodation and cp.isolation
    n = cp.n_zones_per_half
    ctrl = _random_controller(rng, cp)
    before = {name: getattr(ctrl, name).copy() for name in (
        "heater_on", "heater_on_before", "fault_kind", "isolate", "cooled_to", "integral_K")}
    t_zone, blanket, drawing, correction, rate = _sample_inputs(rng, cp)
    cmd = ctrl.execute(t_zone, correction_K=correction, integral_rate_K_per_s=rate,
                       drawing=drawing if drawing_known else None, t_blanket_K=blanket,
                       time_s=3600.0)
    latched_any = False
    for sample in (_samples["controller_sample"], rules.controller_sample):
        for r in range(RUNS):
            state = {name: np.ascontiguousarray(v[:, r]) for name, v in before.items()}
            latched = np.zeros(2 * n, bool)
            refs, base = np.empty(2 * n), np.empty(n)
            sample(state["heater_on"], state["heater_on_before"], state["fault_kind"], latched,
                   state["isolate"], refs, state["cooled_to"], base, state["integral_K"],
                   t_zone[:, r].copy(), blanket[:, r].copy(), drawing[:, r].copy(),
                   np.zeros(2 * n, bool), cp.hold_profile_K.copy(),
                   correction[:, r] + before["integral_K"][:, r], rate[:, r].copy(), True,
                   drawing_known, True, True, 0.5 * cp.hysteresis_K, cp.reference_min_K,
                   cp.reference_max_K, cp.blanket_limit_K, cp.sample_period_s,
                   cp.integral_limit_K)
            np.testing.assert_array_equal(state["heater_on"], cmd[:, r])
            np.testing.assert_array_equal(state["heater_on_before"], before["heater_on"][:, r])
            np.testing.assert_array_equal(refs, ctrl.references[:, r])
            np.testing.assert_array_equal(base, ctrl.base[:, r])
            for name in ("fault_kind", "isolate", "cooled_to", "integral_K"):
                np.testing.assert_array_equal(state[name], getattr(ctrl, name)[:, r],
                                              err_msg=name)
            fresh = before["fault_kind"][:, r] == FAULT_NONE
            np.testing.assert_array_equal(
                np.isfinite(ctrl.detection_time_s[:, r]), latched & fresh)
            latched_any |= latched.any()
    assert latched_any == drawing_known


def test_compiled_sample_off_and_out_of_allocation():
    """``running`` false: every command off, the references at their minimum (as
    ``MODE_OFF``); a flagged thermocouple takes its zone out of the allocation (its
    heater off, its station's other zone carrying the differential), in the compiled and
    the plain function alike."""
    rng = np.random.default_rng(7)
    cp = controller_preset("robust", sensor_check=False)
    n = cp.n_zones_per_half
    t_zone, blanket, drawing, correction, rate = _sample_inputs(rng, cp)
    tc_flagged = rng.random(2 * n) < 0.3
    results = []
    for sample in (_samples["controller_sample"], rules.controller_sample):
        for running in (False, True):
            cmd, before = np.ones(2 * n, bool), np.zeros(2 * n, bool)
            kind, isolate = np.zeros(2 * n, np.int8), np.zeros(2 * n, bool)
            refs, cooled, base = np.empty(2 * n), np.full(n, np.inf), np.empty(n)
            integral = np.zeros(n)
            sample(cmd, before, kind, np.zeros(2 * n, bool), isolate, refs, cooled, base,
                   integral, t_zone[:, 0].copy(), blanket[:, 0].copy(), drawing[:, 0].copy(),
                   tc_flagged, cp.hold_profile_K.copy(), correction[:, 0].copy(),
                   rate[:, 0].copy(), running, False, True, True, 0.5 * cp.hysteresis_K,
                   cp.reference_min_K, cp.reference_max_K, cp.blanket_limit_K,
                   cp.sample_period_s, cp.integral_limit_K)
            if not running:
                assert not cmd.any() and (refs == cp.reference_min_K).all()
            else:
                assert not cmd[tc_flagged].any()
            results.append((cmd, refs, integral))
    for a, b in zip(results[:2], results[2:], strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def _random_check(rng, cp):
    """A thermocouple check over ``RUNS`` runs in a random state (before its first
    prediction, so that its prior is its estimate)."""
    check = thermocouple_check(cp, RUNS)
    m = len(check.design.c)
    check.estimate_K = check.estimate_K + rng.normal(0.0, 2.0, check.estimate_K.shape)
    check.residual_K = rng.normal(0.0, 1.0, (m, RUNS))
    check.residual_max_K = np.abs(check.residual_K) + rng.random((m, RUNS))
    check.jump_max_K = rng.random((m, RUNS))
    check.over = rng.integers(0, 2, (m, RUNS))
    check.flat = rng.integers(0, cp.flatline_samples, (m, RUNS))
    check.flagged = rng.random((m, RUNS)) < 0.1
    return check


@pytest.mark.parametrize("seed", range(4))
def test_compiled_observer_test_equals_the_check(seed):
    """Each run's compiled ``observer_test`` equals :meth:`ThermocoupleCheck.update` over
    the batch (residuals, their maxima, counts, flags and their times, suspects) and its
    estimate update, and so does the plain-Python function run by run on scalars."""
    rng = np.random.default_rng(seed)
    cp = controller_preset("robust", residual_threshold_K=(1.5,) * 20, residual_persistence=3)
    check = _random_check(rng, cp)
    d = check.design
    m = len(d.c)
    predicted = check.estimate_K[d.c]
    readings = predicted + rng.normal(0.0, 1.5, (m, RUNS))
    readings[rng.random((m, RUNS)) < 0.05] = 1500.0  # out of the plausible range
    check.previous_K = np.where(rng.random((m, RUNS)) < 0.2, readings,
                                readings + rng.normal(0.0, 0.1, (m, RUNS)))
    before = {name: getattr(check, name).copy() for name in (
        "residual_K", "residual_max_K", "jump_max_K", "over", "flat", "previous_K",
        "flagged")}
    prior = check.estimate_K.copy()
    used = check.update(readings, np.zeros((m, RUNS), bool), 60.0)
    for test in (_samples["observer_test"], rules.observer_test):
        for r in range(RUNS):
            state = {name: np.ascontiguousarray(v[:, r]) for name, v in before.items()}
            fresh, suspect = np.zeros(m, bool), np.zeros(m, bool)
            innovation = np.empty(m)
            test(readings[:, r].copy(), predicted[:, r].copy(), state["residual_K"],
                 state["residual_max_K"], state["jump_max_K"], state["over"], state["flat"],
                 state["previous_K"], state["flagged"], fresh, suspect, innovation,
                 np.ascontiguousarray(check.thresholds_K[:, 0]), check.persistence,
                 np.ascontiguousarray(check.jumps_K[:, 0]), check.flatline_K,
                 check.flatline_samples, check.reading_min_K, check.reading_max_K)
            for name, value in state.items():
                np.testing.assert_array_equal(value, getattr(check, name)[:, r], err_msg=name)
            np.testing.assert_array_equal(suspect, check.suspect[:, r])
            np.testing.assert_array_equal(fresh, np.isfinite(check.detection_time_s[:, r]))
            # (one column of a matrix product: BLAS may sum in another order)
            np.testing.assert_allclose(prior[:, r] + d.gain @ innovation,
                                       check.estimate_K[:, r], rtol=1e-15, atol=1e-12)
            np.testing.assert_array_equal(
                np.where(suspect, check.estimate_K[d.c, r], readings[:, r]), used[:, r])
    assert check.suspect.any() and (check.suspect ^ True).any()
    assert np.isfinite(check.detection_time_s).any()
