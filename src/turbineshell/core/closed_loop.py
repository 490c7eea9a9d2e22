"""The closed loop of plant, deflection estimator and controller, in process.

This is the same loop the co-simulation master runs over the three FMUs, in
the same order, on the same core, vectorised over runs (trailing axis), so a
batch of scenarios costs one set of array operations per step.

Order within communication step ``k`` (time ``t_k = k dt``), identical to
``orchestration.master``:

1. read the plant's zone temperatures at ``t_k``;
2. at controller sample instants (every ``sample_period_s``): estimate the
   deflection from the zone temperatures alone (end cells from their
   neighbours), run the controller, hold the heater commands;
3. apply input overrides (a stuck relay forces its heater on from its onset,
   the controller is not told) and step the plant from ``t_k`` to ``t_k+1``
   with the commands held.

Evaluation uses the *true* deflection from all shell nodes, independent of
what the controller sees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .controller import MODE_OFF, CascadedController, ControllerParameters, hold_reached
from .deflection import DeflectionModel
from .parameters import HotShutdownProfile, PlantConditions, ShellParameters
from .thermal import FusedStepper, ThermalModel
from .validation import check_int_range, check_range


@dataclass(frozen=True)
class ConditionsChange:
    """Plant conditions that take effect at a communication step (a fault onset).

    Parameters
    ----------
    step : int
        First communication step (``t = step * dt``) the new conditions apply to.
    conditions : tuple of PlantConditions
        One per run.
    """

    step: int
    conditions: tuple


@dataclass
class Trajectory:
    """Recorded time series of one batch (arrays carry a trailing runs axis).

    Attributes
    ----------
    time_s : ndarray, shape (n_rec,)
    shell_K : ndarray, shape (n_rec, 2 (n + 2), n_runs)
        Upper nodes then lower nodes [K].
    blanket_K : ndarray, shape (n_rec, 2 n, n_runs)
    rotor_K : ndarray, shape (n_rec, n_runs)
    deflection_m : ndarray, shape (n_rec, n + 1, n_runs)
        True deflection at the zone stations and mid-span [m].
    deflection_estimate_m : ndarray, shape (n_rec, n, n_runs)
        The controller's estimate at the zone stations [m].
    heater_command : ndarray, shape (n_rec, 2 n, n_runs)
        Controller outputs held over the step starting at each record (bool).
    heater_on : ndarray, shape (n_rec, 2 n, n_runs)
        Effective heater states after overrides and faults (bool).
    references_K : ndarray, shape (n_rec, 2 n, n_runs)
    heater_energy_J, loss_energy_J : ndarray, shape (n_rec, n_runs)
    """

    time_s: np.ndarray
    shell_K: np.ndarray
    blanket_K: np.ndarray
    rotor_K: np.ndarray
    deflection_m: np.ndarray
    deflection_estimate_m: np.ndarray
    heater_command: np.ndarray
    heater_on: np.ndarray
    references_K: np.ndarray
    heater_energy_J: np.ndarray
    loss_energy_J: np.ndarray


@dataclass
class LoopSummary:
    """Per-run metrics accumulated at every step (no recording needed).

    All arrays have shape ``(n_runs,)`` unless stated.
    """

    mid_max_m: np.ndarray
    mid_min_m: np.ndarray
    abs_max_m: np.ndarray
    switch_ons: np.ndarray = field(repr=False)  # (2 n, n_runs) relay closings commanded
    blanket_max_K: np.ndarray = None
    heater_energy_J: np.ndarray = None
    hold_time_s: np.ndarray = None  # first time a station's cooler zone reached its hold

    def peak_to_peak(self, normaliser_m: float) -> np.ndarray:
        """Mid-span peak-to-peak deflection as a fraction of ``normaliser_m``."""
        return (self.mid_max_m - self.mid_min_m) / normaliser_m


def simulate(
    params: ShellParameters,
    profile: HotShutdownProfile,
    controller: ControllerParameters,
    conditions=None,
    *,
    n_runs: int | None = None,
    duration_s: float = 300 * 3600.0,
    dt_s: float = 60.0,
    input_override: np.ndarray | None = None,
    input_override_step: np.ndarray | None = None,
    changes: tuple[ConditionsChange, ...] = (),
    record_every: int = 0,
    track_hold: bool = True,
    gemm_groups: int | None = None,
) -> tuple[LoopSummary, Trajectory | None]:
    """Run the closed loop for a batch of runs.

    Parameters
    ----------
    params, profile : ShellParameters, HotShutdownProfile
    controller : ControllerParameters
        ``mode = MODE_OFF`` gives the uncontrolled cooldown.
    conditions : PlantConditions or sequence of PlantConditions, optional
        Plant faults and variability at ``t = 0``, shared or one per run.
    n_runs : int, optional
        Number of runs when ``conditions`` is shared.
    duration_s, dt_s : float
        Simulated time and communication step [s]; the duration must be a
        whole number of steps, and the controller sample period a whole
        number of steps too.
    input_override : ndarray of int, shape (2 n, n_runs), optional
        Plant-input overrides, the controller is not told: 1 = relay stuck
        closed (heater forced on), 0 = stuck open (forced off), -1 = none.
    input_override_step : ndarray of int, shape (2 n, n_runs), optional
        First step of each override (default 0).
    changes : tuple of ConditionsChange
        Plant-parameter faults with an onset after ``t = 0``.
    record_every : int
        Record every this many steps (0: no trajectory, summary only).
    track_hold : bool
        Track the time to hold (a few array operations per step).
    gemm_groups : int, optional
        Step up to this many distinct systems group by group with dense
        products (default ``ThermalModel.GEMM_GROUPS``); beyond, run by run.
        Batch studies pass 1 so that a run's arithmetic never depends on which
        other runs share its batch.

    Returns
    -------
    (LoopSummary, Trajectory or None)
    """
    dt_s = check_range("dt_s", dt_s, 1e-3, 1e6)
    n_steps = _whole_steps("duration_s", duration_s, dt_s)
    sample_every = _whole_steps("sample_period_s", controller.sample_period_s, dt_s)
    check_int_range("record_every", record_every, 0, max(n_steps, 1))
    model = ThermalModel(params, conditions, n_runs=n_runs, gemm_groups=gemm_groups)
    runs, lay, n = model.n_runs, model.layout, params.n_zones_per_half
    defl = DeflectionModel(params)
    estimate_map = _estimate_map(defl, n)
    ctrl = CascadedController(controller, runs)
    override = (np.full((2 * n, runs), -1) if input_override is None
                else np.broadcast_to(np.asarray(input_override), (2 * n, runs)))
    onset = (np.zeros((2 * n, runs), int) if input_override_step is None
             else np.broadcast_to(np.asarray(input_override_step), (2 * n, runs)))
    onset_steps = {int(s) for s in np.unique(onset[override >= 0])}
    pending = sorted(changes, key=lambda c: c.step)

    n_rec = n_steps // record_every + 1 if record_every else 0
    rec = _allocate(n_rec, lay, n, runs) if record_every else None
    summary = None
    cmd = np.zeros((2 * n, runs), bool)
    y_est = np.zeros((n, runs))
    hold_time = np.full(runs, np.nan)
    stepper = _Stepper(model, model.initial_state(profile), dt_s)
    forced_on = forced_off = np.zeros((2 * n, runs), bool)
    for k in range(n_steps + 1):
        while pending and pending[0].step == k:
            model = _switch_conditions(model, params, pending.pop(0), runs)
            stepper = _Stepper(model, stepper.x.copy(), dt_s)
        if k in onset_steps:  # an input override starts: recompute the masks once
            active = (override >= 0) & (k >= onset)
            forced_on, forced_off = active & (override == 1), active & (override == 0)
        x = stepper.x
        zone = x[lay.zone_nodes]
        y_true = defl.deflection(x[lay.upper], x[lay.lower])
        summary = _accumulate(summary, y_true, x, lay, cmd, runs)
        if track_hold:
            hold_time[np.isnan(hold_time) & hold_reached(controller, zone)] = k * dt_s
        if k == n_steps:
            break
        if k % sample_every == 0:
            if controller.mode != MODE_OFF:
                y_est = estimate_map @ zone
            previous = ctrl.heater_on
            cmd = ctrl.execute(zone, y_est)
            summary.switch_ons += cmd > previous
        # plant input (overrides, the controller not told), then the plant's own faults
        on = ((cmd | forced_on) & ~forced_off & stepper.working) | stepper.stuck
        if record_every and k % record_every == 0:
            _record(rec, k // record_every, k * dt_s, x, lay, y_true, y_est, cmd, on,
                    ctrl.references)
        stepper.step(on)
    if record_every and n_steps % record_every == 0:
        on = ((cmd | forced_on) & ~forced_off & stepper.working) | stepper.stuck
        _record(rec, n_rec - 1, n_steps * dt_s, x, lay, y_true, y_est, cmd, on, ctrl.references)
    summary.heater_energy_J = x[lay.heater_energy].copy()
    summary.hold_time_s = hold_time
    trajectory = Trajectory(**rec) if record_every else None
    return summary, trajectory


class _Stepper:
    """One dense product per step when the runs share a system, else ThermalModel.step."""

    def __init__(self, model: ThermalModel, x: np.ndarray, dt_s: float):
        self.model, self.dt_s = model, dt_s
        self.working, self.stuck = ~model.failed, model.stuck_on
        self.fused = FusedStepper(model, x, dt_s) if model.n_groups == 1 else None
        self._x = x

    @property
    def x(self) -> np.ndarray:
        return self.fused.x if self.fused is not None else self._x

    def step(self, on: np.ndarray) -> None:
        if self.fused is not None:
            self.fused.step(on)
        else:
            self._x = self.model.step(self._x, on.astype(float), self.dt_s)


def _estimate_map(defl: DeflectionModel, n: int) -> np.ndarray:
    """Matrix from the 20 zone thermocouples to the controller's deflection estimate at
    the zone stations (end cells taken equal to their neighbours)."""
    upper, lower = defl.nodes_from_zones(np.eye(2 * n), n)
    return defl.node_map[:n] @ (upper - lower)


def _whole_steps(name: str, value: float, dt_s: float) -> int:
    steps = round(value / dt_s)
    if steps < 1 or abs(steps * dt_s - value) > 1e-9 * max(value, 1.0):
        raise ValueError(
            f"{name} = {value!r} s is not a whole number (>= 1) of communication steps "
            f"of {dt_s!r} s"
        )
    return steps


def _switch_conditions(model, params, change: ConditionsChange, runs: int) -> ThermalModel:
    if len(change.conditions) != runs:
        raise ValueError(
            f"ConditionsChange at step {change.step} has {len(change.conditions)} conditions "
            f"for {runs} runs"
        )
    return ThermalModel(params, list(change.conditions), gemm_groups=model.gemm_groups)


def _accumulate(summary, y_true, x, lay, cmd, runs):
    mid = y_true[-1]
    absmax = np.abs(y_true).max(axis=0)
    blanket = x[lay.blankets].max(axis=0)
    if summary is None:
        return LoopSummary(mid_max_m=mid.copy(), mid_min_m=mid.copy(), abs_max_m=absmax,
                           switch_ons=np.zeros(cmd.shape, int), blanket_max_K=blanket)
    np.maximum(summary.mid_max_m, mid, out=summary.mid_max_m)
    np.minimum(summary.mid_min_m, mid, out=summary.mid_min_m)
    np.maximum(summary.abs_max_m, absmax, out=summary.abs_max_m)
    np.maximum(summary.blanket_max_K, blanket, out=summary.blanket_max_K)
    return summary


def _allocate(n_rec, lay, n, runs) -> dict:
    nodes = lay.nodes_per_half
    return dict(
        time_s=np.zeros(n_rec),
        shell_K=np.zeros((n_rec, 2 * nodes, runs)),
        blanket_K=np.zeros((n_rec, 2 * n, runs)),
        rotor_K=np.zeros((n_rec, runs)),
        deflection_m=np.zeros((n_rec, n + 1, runs)),
        deflection_estimate_m=np.zeros((n_rec, n, runs)),
        heater_command=np.zeros((n_rec, 2 * n, runs), bool),
        heater_on=np.zeros((n_rec, 2 * n, runs), bool),
        references_K=np.zeros((n_rec, 2 * n, runs)),
        heater_energy_J=np.zeros((n_rec, runs)),
        loss_energy_J=np.zeros((n_rec, runs)),
    )


def _record(rec, i, t, x, lay, y_true, y_est, cmd, on, refs):
    rec["time_s"][i] = t
    rec["shell_K"][i] = x[lay.shell]
    rec["blanket_K"][i] = x[lay.blankets]
    rec["rotor_K"][i] = x[lay.rotor]
    rec["deflection_m"][i] = y_true
    rec["deflection_estimate_m"][i] = y_est
    rec["heater_command"][i] = cmd
    rec["heater_on"][i] = on > 0.5
    rec["references_K"][i] = refs
    rec["heater_energy_J"][i] = x[lay.heater_energy]
    rec["loss_energy_J"][i] = x[lay.loss_energy]


def uncontrolled_peak_m(params: ShellParameters, profile: HotShutdownProfile,
                        duration_s: float = 300 * 3600.0, dt_s: float = 60.0) -> float:
    """Peak |deflection| of the nominal uncontrolled cooldown: the normaliser [m]."""
    summary, _ = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                          duration_s=duration_s, dt_s=dt_s)
    return float(summary.abs_max_m[0])


__all__ = [
    "ConditionsChange",
    "LoopSummary",
    "PlantConditions",
    "Trajectory",
    "simulate",
    "uncontrolled_peak_m",
]
