"""The in-process loop's exchange orders: Jacobi (libcosim's, commands one step late, the
estimate one step old) against Gauss-Seidel. The FMU master's Jacobi scheme is held
against this loop in ``tests/test_master.py``."""

from __future__ import annotations

import numpy as np
import pytest

from turbineshell.core import preset
from turbineshell.core.closed_loop import SCHEMES, simulate
from turbineshell.core.controller import controller_preset
from turbineshell.core.deflection import DeflectionModel
from turbineshell.core.thermal import StateLayout
from turbineshell.faults import parse_faults, to_core

HOURS = 6.0


def _run(scheme, controller="robust", specs=()):
    p, profile = preset()
    faults = to_core(parse_faults(list(specs)), 60.0) if specs else {}
    return simulate(p, profile, controller_preset(controller, p), duration_s=HOURS * 3600.0,
                    dt_s=60.0, record_every=1, scheme=scheme, **faults)


@pytest.mark.parametrize("controller", ["robust", "paper"])
def test_jacobi_delivers_every_command_one_step_late(controller):
    """The plant's input over step k is the controller's command of step k - 1 (all off
    in step 0); under Gauss-Seidel it is the command of step k."""
    _, jacobi = _run("jacobi", controller)
    cmd, on = jacobi.heater_command[:, :, 0], jacobi.heater_on[:, :, 0]
    assert cmd.any() and not on[0].any()
    np.testing.assert_array_equal(on[1:], cmd[:-1])
    _, gs = _run("gauss-seidel", controller)
    np.testing.assert_array_equal(gs.heater_on[:, :, 0], gs.heater_command[:, :, 0])


def test_jacobi_gives_the_controller_the_estimate_of_the_step_before():
    """The estimate the controller got at step k is the estimator's of the readings at
    step k - 1 (step 0: of the initial temperatures)."""
    p, _ = preset()
    n = p.n_zones_per_half
    _, traj = _run("jacobi")
    estimate = DeflectionModel(p).zone_estimate_map(n)
    zones = traj.shell_K[:, StateLayout(n).zone_nodes, 0]  # the shell is the state's head
    expected = np.vstack([zones[:1], zones[:-2]]) @ estimate.T
    np.testing.assert_allclose(traj.deflection_estimate_m[:-1, :, 0], expected,
                               rtol=0, atol=1e-15)
    assert np.abs(np.diff(expected, axis=0)).max() > 1e-7  # the estimate moves: a test


def test_jacobi_still_latches_a_stuck_relay():
    """The robust controller learns the latency and still latches a relay stuck closed
    after its onset (the two-sample feedback test reads no switching relay as stuck)."""
    summary, traj = _run("jacobi", specs=["stuck_on:7@2h"])
    assert summary.fault_kind[6, 0] == 2
    assert (summary.fault_kind[:, 0] != 0).sum() == 1  # and nothing else
    assert summary.detection_time_s[6, 0] > 2 * 3600.0


def test_an_unknown_scheme_is_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match="gauss-seidel, jacobi") as err:
        _run("seidel")
    assert "'seidel'" in str(err.value)
    assert SCHEMES == ("gauss-seidel", "jacobi")
