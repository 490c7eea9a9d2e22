"""Compiled batch engine of the closed loop, for studies with a system per run.

:func:`turbineshell.core.closed_loop.simulate` steps a batch with numpy array
operations across the runs. That is fast when the runs share one discretised
system (one dense product per step), but a study in which every scenario has
its own component-variability draw has one ``(45 x 66)`` step matrix *per run*
(24 KB): stepping them all per step streams every matrix through memory at
every step, and numpy's per-call overhead on small arrays dominates.

This module runs the *same* loop run by run, with each run's matrices held in
the core's L1 cache for all of its steps, in a kernel compiled with numba. A
step is one register-blocked product ``[Phi | gamma] [T; 1]`` written over the
state in place, with the rows of ``Gamma`` of the heaters that are on added to
the sums while they are still in registers (the list of those heaters is
rebuilt only when a relay switches), and one small product for the outer-loop
correction and the true deflection; the layout's sizes are compiled in as
constants. Everything physical comes from the core: the step matrices
(:meth:`ThermalModel.step_matrices`, exact zero-order hold), the deflection maps
(:class:`~turbineshell.core.deflection.DeflectionModel`), the controller's
references and relay rule (:mod:`turbineshell.core.controller`), the fault
masks. Only the stepping loop is written again, and
``tests/test_batch.py`` checks it against :func:`simulate` (identical heater
switching, temperatures within 1e-9 K) and, through the campaign tests,
against the FMU co-simulation. Systems are built and stepped
:data:`RUNS_PER_PASS` runs at a time, which bounds the memory of any batch.

Order within step ``k``, as in :mod:`turbineshell.core.closed_loop`: read the
zone temperatures; the true deflection (statistics); at controller samples
the outer-loop correction, the references and the relays; the effective
heater inputs ``(cmd & pass) | on``; the exact step.

Scope: faults and variability fixed from ``t = 0`` (what a campaign needs);
onsets during the run go through :func:`simulate`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np

from turbineshell.core.units import COOLDOWN_S

from . import _products
from .core import rules
from .core.closed_loop import LoopSummary, OutputMap, input_masks
from .core.controller import (
    FAULT_FAILED,
    FAULT_STUCK,
    MODE_FULL,
    MODE_OFF,
    ControllerParameters,
    thermocouple_check,
)
from .core.deflection import DeflectionModel
from .core.observer import with_disturbances
from .core.parameters import HotShutdownProfile, PlantConditions, ShellParameters
from .core.sensors import TC_OPEN_READING_K, SensorFaults
from .core.thermal import StateLayout, ThermalModel
from .core.validation import check_range, whole_steps

#: Rows per block of the plant step product and of the output product: each block's
#: sums stay in registers (12 and 6 AVX2 vectors) while ``x`` is read once per block.
STEP_BLOCK, OUT_BLOCK = 48, 32
#: Runs whose systems are built and stepped together, which bounds a batch's memory
#: (a 3,098-scenario chunk in one pass: 461 MB peak RSS per worker; in passes of 256:
#: 259 MB, benchmarks/bench_campaign.py).
RUNS_PER_PASS = 256
#: The default layout's (10 zones per half) temperatures and outputs (without and with
#: integral action): products of exactly these many rows (within the blocks above)
#: skip the zero padding rows, 5 % of a step (measured); other layouts use whole blocks.
EXACT_STEP_ROWS, EXACT_OUT_ROWS = 45, (21, 31)


def product_source(rows: int) -> str:
    """Source of ``product_<rows>(mt, x, out)``: ``out[:rows] = mt.T @ x`` with one
    named accumulator per row, which the compiler packs into vector registers (the
    sums run over ``j`` in order, so the result does not depend on the packing)."""
    return _blocked_source(
        f"product_{rows}(mt, x, out)", rows, heaters=False,
        doc=f'``out[:{rows}] = mt.T @ x`` for ``mt`` of shape ``(width, {rows})``.')


def step_source(rows: int) -> str:
    """Source of ``step_<rows>(mt, gam, active, n_active, x, out)``: ``out[:rows] =
    mt.T @ x + gam[active[0]] + ... + gam[active[n_active - 1]]``, the heater rows
    added to the sums while they are still in registers. Every ``x`` is read before
    the first store, so ``out`` may be ``x`` itself (a step in place)."""
    return _blocked_source(
        f"step_{rows}(mt, gam, active, n_active, x, out)", rows, heaters=True,
        doc=f"``out[:{rows}] = mt.T @ x + gam[active[:n_active]].sum(axis=0)`` for\n"
            f"    ``mt`` of shape ``(width, {rows})`` and ``gam`` of shape\n"
            f"    ``(n_zones, {rows})``; ``out`` may be ``x``.")


def _blocked_source(signature: str, rows: int, heaters: bool, doc: str) -> str:
    """The register-blocked product shared by :func:`product_source` and
    :func:`step_source`, with the heater-row loop when ``heaters``."""

    def each_row(line: str) -> str:
        return "\n".join(line.format(b=b) for b in range(rows))

    heat = ("    for q in range(n_active):\n        z = active[q]\n"
            + each_row("        s{b} += gam[z, {b}]") + "\n") if heaters else ""
    return (f'def {signature}:\n    """{doc}"""\n    x0 = x[0]\n'
            + each_row("    s{b} = x0 * mt[0, {b}]")
            + "\n    for j in range(1, mt.shape[0]):\n        xj = x[j]\n"
            + each_row("        s{b} += xj * mt[j, {b}]") + "\n" + heat
            + each_row("    out[{b}] = s{b}") + "\n")


def generated_products() -> str:
    """The text of :mod:`turbineshell._products` (``python -m turbineshell.batch``)."""
    head = ('"""Register-blocked products of the compiled batch engine. Generated by\n'
            '``python -m turbineshell.batch`` (from ``step_source`` and ``product_source``):\n'
            'do not edit."""\n')
    body = "\n\n".join([step_source(STEP_BLOCK), step_source(EXACT_STEP_ROWS),
                         product_source(OUT_BLOCK)]
                        + [product_source(rows) for rows in EXACT_OUT_ROWS])
    return head + "\n\n" + body


def _make_kernel(nz: int, n_diff: int, n_st: int, n_temperatures: int, n_control: int):
    """The kernel for ``nz`` zones, ``n_diff`` node differentials, ``n_st`` stations,
    ``n_temperatures`` states and ``n_control`` controller rows of the output map
    (``n`` without integral action, ``2 n`` with), which it holds as constants: its
    short loops then unroll and vectorise (10 % faster than with the sizes read from
    the arrays), and the default layout's products skip their padding rows. numba
    caches one machine code per layout."""
    exact_step = n_temperatures == EXACT_STEP_ROWS <= STEP_BLOCK
    n_out_rows = n_control + n_st
    exact_out = n_out_rows in EXACT_OUT_ROWS and n_out_rows <= OUT_BLOCK
    out_exact = _out_exact[n_out_rows] if exact_out else _out_product
    integrating = n_control > nz // 2
    relay, reference_pair, zone_command = _rules["relay"], _rules["reference_pair"], \
        _rules["zone_command"]
    blanket_permits, effective_heater = _rules["blanket_permits"], _rules["effective_heater"]
    feedback_failed, feedback_stuck = _rules["feedback_failed"], _rules["feedback_stuck"]
    can_raise_differential, integral_update = _rules["can_raise_differential"], \
        _rules["integral_update"]
    thermocouple_reading, residual_count = _rules["thermocouple_reading"], \
        _rules["residual_count"]
    flatline_count, sensor_flag = _rules["flatline_count"], _rules["sensor_flag"]

    def kernel(plant, layout, control, timing, results, sensing):
        """Closed loop of every run, run by run (compiled by numba; see the module docstring).

        Five tuples, named by what they hold (see :func:`simulate_batch`, which packs them):
        ``plant = (step_t, gam_t, group, pass_, on, x0)``, ``layout = (zones, diffs,
        blanket0)``, ``control = (out_t, offset, hold, mode, half_band, inner_corr,
        ref_min, ref_max, logic, blanket_limit, integral_limit)``, ``timing = (n_steps,
        sample_every, dt_s)`` and the outputs it fills, ``results = (y_max, y_min,
        blanket_max, relay_operations, on_steps, fault_kind, detection_s, rec_t,
        rec_cmd)``.

        System ``g`` is ``step_t[g]``, the columns of ``[Phi | gamma]`` in blocks of
        :data:`STEP_BLOCK` rows, ``(n_blocks, n_temperatures + 1, STEP_BLOCK)`` (zero rows
        pad the last block; row ``n_temperatures`` is the identity on the constant 1), and
        ``gam_t[g]``, the heater columns of ``Gamma`` as rows in the same blocks,
        ``(n_blocks, n_zones, STEP_BLOCK)``: a step is one product plus one row per heater
        that is on. ``out_t`` maps the node differentials ``T_u,i - T_l,i`` (``i`` in
        node order) to the outer-loop correction ``K e`` (first ``n``), with integral
        action ``K_i e`` (next ``n``), then the true deflection (``n_stations``), in
        blocks of :data:`OUT_BLOCK` outputs, ``(n_blocks, n_differentials, OUT_BLOCK)``.
        ``zones = (upper, lower)``: state index of zone 1 and of zone n + 1 (zones of a
        half are consecutive states), ``diffs`` the same for node 0 of each half.
        ``logic = (accommodation, isolation acting)``. Arrays are run-major:
        ``(n_runs, ...)``. The control rules are :mod:`turbineshell.core.rules`.

        ``sensing = (s_mode, s_onset, s_bias, s_drift, s_any, checking, ob_phi, ob_gam,
        ob_gain, ob_c, ob_x0, n_dist, ob_mt, ob_heat, ob_gain_t, thresholds, persistence,
        jumps, flat_tol, flat_n, read_min, read_max, est_rows, open_K, sensor_s,
        residual_max)``: the thermocouple faults
        per run and zone (:class:`~turbineshell.core.sensors.SensorFaults`), whether the
        controller checks its thermocouples, the observer's matrices
        (:func:`~turbineshell.core.observer.observer_design`, ``ob_gam``'s last column
        the ambient input; its last ``n_dist`` states the zones' disturbances, stepped
        by their structure, not by the dense matrix; ``ob_mt``, ``ob_heat`` and
        ``ob_gain_t`` the same prediction and gain in the blocked layout of the plant's
        step and output products), the test's settings, ``est_rows``
        what a reading's change adds to the controller rows (``-[K; K_i] E``), the
        open-circuit reading, and the outputs: when each thermocouple was flagged [s]
        and its largest |residual| [K].
        The order is :class:`~turbineshell.core.observer.ThermocoupleCheck.update`'s.
        """
        step_t, gam_t, group, pass_, on, x0 = plant
        zones, diffs, blanket0 = layout
        (out_t, offset, hold, mode, half_band, inner_corr, ref_min, ref_max, logic,
         blanket_limit, integral_limit) = control
        n_steps, sample_every, dt_s = timing
        (y_max, y_min, blanket_max, relay_operations, on_steps, fault_kind, detection_s,
         rec_t, rec_cmd) = results
        (s_mode, s_onset, s_bias, s_drift, s_any, checking, ob_phi, ob_gam, ob_gain, ob_c,
         ob_x0, n_dist, ob_mt, ob_heat, ob_gain_t, thresholds, persistence, jumps, flat_tol,
         flat_n, read_min, read_max, est_rows, open_K, sensor_s, residual_max) = sensing
        n = nz // 2
        n_runs, nt = x0.shape
        n_blocks = step_t.shape[1]
        rows = n_blocks * STEP_BLOCK
        n_out = out_t.shape[0] * OUT_BLOCK
        record = rec_t.shape[1] > 0
        accommodating, isolating = logic[0], logic[1]
        period = sample_every * dt_s
        x = np.zeros(max(rows, nt + 1))
        xn = np.zeros(rows)
        d = np.empty(n_diff)
        out = np.zeros(n_out)
        cmd = np.zeros(nz, np.bool_)
        before = np.zeros(nz, np.bool_)  # the commands of the sample before the last
        eff = np.zeros(nz, np.bool_)  # energised over the last step: the power feedback
        flagged = np.zeros(nz, np.bool_)
        isolated = np.zeros(nz, np.bool_)
        active = np.zeros(nz, np.int64)
        zone_ops = np.zeros(nz, np.int64)
        heated = np.zeros(nz, np.int64)
        bz = np.empty(nz)
        refs = np.empty(nz)
        tz = np.empty(nz)
        cooled = np.empty(n)
        corr = np.empty(n)
        integral = np.zeros(n)
        ymax = np.empty(n_st)
        ymin = np.empty(n_st)
        zu, zl, du, dl = zones[0], zones[1], diffs[0], diffs[1]
        # the thermocouples: readings, what the controller uses, the observer
        reading = np.empty(nz)
        used = np.empty(nz)
        frozen = np.zeros(nz)
        no = ob_phi.shape[0]  # observer states: the temperatures, and any disturbances
        nt_ob = no - n_dist
        blocked_ob = checking and nt_ob == EXACT_STEP_ROWS
        xt = np.ones(nt_ob + 1)  # the temperatures and the constant 1 of the blocked step
        gain_out = np.zeros(ob_gain_t.shape[0] * OUT_BLOCK)
        xh = np.empty(no)
        prior = np.empty(no)
        innovation = np.empty(nz)
        last_e = np.zeros(nz)
        over = np.zeros(nz, np.int64)
        flat = np.zeros(nz, np.int64)
        previous = np.empty(nz)
        tc_flag = np.zeros(nz, np.bool_)
        suspect = np.zeros(nz, np.bool_)
        outa = np.zeros(nz, np.bool_)
        for r in range(n_runs):
            phi_t, gam = step_t[group[r]], gam_t[group[r]]
            x[:nt] = x0[r]
            x[nt] = 1.0
            bz[:] = -np.inf
            cmd[:] = False
            before[:] = False
            eff[:] = False
            flagged[:] = False
            isolated[:] = False
            zone_ops[:] = 0
            heated[:] = 0
            cooled[:] = np.inf
            integral[:] = 0.0
            ymax[:] = -np.inf
            ymin[:] = np.inf
            n_active = 0
            countdown = 0
            mismatch = False
            switched = True  # build the list at the first sample
            faulty_tc = s_any[r]
            xh[:] = ob_x0
            started = False
            over[:] = 0
            flat[:] = 0
            previous[:] = np.nan
            last_e[:] = 0.0
            tc_flag[:] = False
            suspect[:] = False
            for k in range(n_steps + 1):
                # node differentials; from them the controller rows (out[:n_control]) and
                # the true deflection (out[n_control:]), whose extremes are the metrics
                for m in range(n_diff):
                    d[m] = x[du + m] - x[dl + m]
                if exact_out:
                    out_exact(out_t[0], d, out)
                else:
                    for b in range(out_t.shape[0]):
                        _out_product(out_t[b], d, out[b * OUT_BLOCK:])
                for s in range(n_st):
                    ymax[s] = max(ymax[s], out[n_control + s])
                    ymin[s] = min(ymin[s], out[n_control + s])
                for z in range(nz):
                    bz[z] = max(bz[z], x[blanket0 + z])
                if record:
                    for i in range(nt):
                        rec_t[r, k, i] = x[i]
                if k == n_steps:
                    break
                if faulty_tc:  # a stuck thermocouple freezes at its onset step
                    for z in range(nz):
                        if s_mode[r, z] == 2 and s_onset[r, z] == k:
                            frozen[z] = x[zu + z] if z < n else x[zl + z - n]
                if countdown == 0:  # a controller sample (a counter: no division per step)
                    countdown = sample_every
                    for j in range(n):
                        tz[j] = x[zu + j]
                        tz[n + j] = x[zl + j]
                    moved = faulty_tc
                    for z in range(nz):
                        reading[z] = tz[z]
                        if faulty_tc:
                            reading[z] = thermocouple_reading(
                                tz[z], s_mode[r, z], (k - s_onset[r, z]) * dt_s, frozen[z],
                                s_bias[r, z], s_drift[r, z], open_K)
                        used[z] = reading[z]
                    if checking:  # predict, test, update (ThermocoupleCheck.update)
                        if started:
                            # the temperatures' block of Phi, then the disturbances (which
                            # stay) added at their zone elements: the augmented matrix's
                            # structure (with_disturbances), without its zeros
                            if blocked_ob:  # the plant's register-blocked step, same layout
                                xt[:nt_ob] = xh[:nt_ob]
                                _step_exact(ob_mt, ob_heat, active, n_active, xt, prior)
                            else:
                                for i in range(nt_ob):
                                    acc = ob_gam[i, nz]
                                    for q in range(nt_ob):
                                        acc += ob_phi[i, q] * xh[q]
                                    for a in range(n_active):
                                        acc += ob_gam[i, active[a]]
                                    prior[i] = acc
                            for i in range(nt_ob, no):
                                prior[i] = xh[i]
                                prior[ob_c[i - nt_ob]] += xh[i]
                        else:
                            prior[:] = xh
                            started = True
                        for z in range(nz):
                            e = reading[z] - prior[ob_c[z]]
                            residual_max[r, z] = max(residual_max[r, z], abs(e))
                            over[z] = residual_count(over[z], e, thresholds[z])
                            flat[z] = flatline_count(flat[z], reading[z], previous[z], flat_tol)
                            previous[z] = reading[z]
                            flag = sensor_flag(tc_flag[z], over[z], persistence, e,
                                               last_e[z], jumps[z], flat[z], flat_n,
                                               reading[z], read_min, read_max)
                            last_e[z] = e
                            if flag and not tc_flag[z]:
                                sensor_s[r, z] = k * dt_s
                            tc_flag[z] = flag
                            suspect[z] = flag | (over[z] > 0) | (flat[z] > 0)
                            innovation[z] = 0.0 if suspect[z] else e
                            moved |= suspect[z]
                        if blocked_ob:  # xh = prior + L e, L in blocks of OUT_BLOCK rows
                            for b in range(ob_gain_t.shape[0]):
                                _out_product(ob_gain_t[b], innovation, gain_out[b * OUT_BLOCK:])
                            for i in range(no):
                                xh[i] = prior[i] + gain_out[i]
                        else:
                            for i in range(no):
                                acc = prior[i]
                                for z in range(nz):
                                    acc += ob_gain[i, z] * innovation[z]
                                xh[i] = acc
                        for z in range(nz):
                            if suspect[z]:
                                used[z] = xh[ob_c[z]]
                    # running minimum of each station's cooler zone, floored at the hold profile
                    for j in range(n):
                        cooled[j] = min(cooled[j], used[j], used[n + j])
                    if mode != MODE_OFF:  # (off: cmd stays all False, as it starts)
                        # latch what the power feedback contradicts; either rule needs the
                        # feedback to differ from the command, which ``mismatch`` (set with
                        # the list of energised heaters) tells without a pass over the zones
                        if accommodating and mismatch:
                            for z in range(nz):
                                if not flagged[z] and eff[z] != cmd[z]:
                                    failed = feedback_failed(cmd[z], before[z], eff[z])
                                    stuck = feedback_stuck(cmd[z], before[z], eff[z])
                                    if failed | stuck:
                                        flagged[z] = True
                                        fault_kind[r, z] = FAULT_FAILED if failed else FAULT_STUCK
                                        detection_s[r, z] = k * dt_s
                                        if stuck & isolating:
                                            isolated[z] = True
                                            switched = True
                        if mode == MODE_FULL:  # c = K (y_des - E dT) + i, K folded into the map
                            for j in range(n):
                                corr[j] = out[j] + offset[j] + integral[j]
                                if moved:  # the estimate from what is used, not the truth
                                    for z in range(nz):
                                        corr[j] += est_rows[j, z] * (used[z] - tz[z])
                        else:
                            corr[:] = inner_corr
                        # out of the allocation: a latched heater fault, or a thermocouple
                        # fault (a zone only estimated is not heated blind)
                        for z in range(nz):
                            outa[z] = flagged[z] | tc_flag[z]
                        for j in range(n):
                            base = max(cooled[j], hold[j])
                            refs[j], refs[n + j] = reference_pair(
                                base, corr[j], outa[j], outa[n + j], ref_min, ref_max)
                        for z in range(nz):  # relay: on below the band, off above, else held
                            before[z] = cmd[z]
                            new = zone_command(
                                relay(cmd[z], used[z], refs[z], half_band),
                                blanket_permits(x[blanket0 + z], blanket_limit), outa[z])
                            flip = new ^ cmd[z]
                            switched |= flip
                            zone_ops[z] += flip & new
                            cmd[z] = new
                        if integrating and mode == MODE_FULL:
                            for j in range(n):
                                rate = out[n + j] + offset[n + j]
                                if moved:
                                    for z in range(nz):
                                        rate += est_rows[n + j, z] * (used[z] - tz[z])
                                # only the authority in the direction of the step matters
                                can_raise = rate > 0.0 and can_raise_differential(
                                    refs[j], used[n + j], refs[n + j], outa[j], outa[n + j],
                                    ref_max, half_band)
                                can_lower = rate < 0.0 and can_raise_differential(
                                    refs[n + j], used[j], refs[j], outa[n + j], outa[j],
                                    ref_max, half_band)
                                integral[j] = integral_update(
                                    integral[j], rate, period, can_raise, can_lower,
                                    integral_limit)
                    # the effective inputs as the list of heaters that are energised; it
                    # changes only when a relay switches (a few steps in a hundred)
                    if switched:
                        switched = False
                        n_active = 0
                        mismatch = False
                        for z in range(nz):
                            eff[z] = effective_heater(cmd[z], pass_[r, z], on[r, z], isolated[z])
                            mismatch |= eff[z] != cmd[z]
                            if eff[z]:
                                active[n_active] = z
                                n_active += 1
                countdown -= 1
                if record:
                    for z in range(nz):
                        rec_cmd[r, k, z] = cmd[z]
                for q in range(n_active):
                    heated[active[q]] += 1
                # the exact step: in place when one block holds the state
                if exact_step:  # rows 0..nt-1 only: x[nt] = 1 is past them
                    _step_exact(phi_t[0], gam[0], active, n_active, x, x)
                elif n_blocks == 1:
                    _step(phi_t[0], gam[0], active, n_active, x, x)
                else:
                    for b in range(n_blocks):
                        _step(phi_t[b], gam[b], active, n_active, x, xn[b * STEP_BLOCK:])
                    x[:rows] = xn
            for s in range(n_st):
                y_max[r, s] = ymax[s]
                y_min[r, s] = ymin[s]
            blanket_max[r] = bz.max()
            relay_operations[r] = zone_ops
            on_steps[r] = heated

    return kernel


# Compiled lazily, at the first call; numba caches the machine code next to these files.
# The products need the superword-level vectoriser (off in numba by default) to pack
# their named accumulators into vector registers: twice as fast, same sums in the same
# order. It is a compile-time switch of this process's numba.
numba.config.SLP_VECTORIZE = 1
_JIT = dict(cache=True, nogil=True, boundscheck=False, fastmath={"contract"})
# (a stale products module still imports, so that `python -m turbineshell.batch` can
# regenerate it after a change of the block sizes)
_step, _step_exact, _out_product = (
    numba.njit(**_JIT)(getattr(_products, name, lambda: None)) for name in (
        f"step_{STEP_BLOCK}", f"step_{EXACT_STEP_ROWS}", f"product_{OUT_BLOCK}"))
_out_exact = {rows: numba.njit(**_JIT)(getattr(_products, f"product_{rows}", lambda: None))
              for rows in EXACT_OUT_ROWS}
#: The control rules, compiled from the very functions the controller calls on arrays.
_rules = {name: numba.njit(**_JIT)(getattr(rules, name)) for name in (
    "relay", "reference_pair", "zone_command", "blanket_permits", "effective_heater",
    "feedback_failed", "feedback_stuck", "can_raise_differential", "integral_update",
    "thermocouple_reading", "residual_count", "flatline_count", "sensor_flag")}


@functools.lru_cache(maxsize=8)
def _kernel(nz: int, n_diff: int, n_st: int, n_temperatures: int, n_control: int):
    """The compiled kernel for a layout (see :func:`_make_kernel`)."""
    return numba.njit(**_JIT)(_make_kernel(nz, n_diff, n_st, n_temperatures, n_control))


def _blocks(columns: np.ndarray, block: int) -> np.ndarray:
    """``(g, width, n_blocks block)`` -> contiguous ``(g, n_blocks, width, block)``."""
    g, width, rows = columns.shape
    return np.ascontiguousarray(columns.reshape(g, width, rows // block, block)
                                .transpose(0, 2, 1, 3))


def _zone_starts(lay, n: int) -> np.ndarray:
    """State index of zone 1 and of zone n + 1: the kernel reads a half's zones as
    consecutive states, which the layout guarantees (checked here)."""
    upper, lower = lay.zone_nodes[:n], lay.zone_nodes[n:]
    if not (np.array_equal(upper, upper[0] + np.arange(n))
            and np.array_equal(lower, lower[0] + np.arange(n))):
        raise ValueError(f"zone nodes {lay.zone_nodes} are not consecutive within a half")
    return np.array([upper[0], lower[0]])


def _output_blocks(outputs: OutputMap, lay) -> np.ndarray:
    """The output map's columns put in node order (the kernel forms the differentials
    ``T_u,i - T_l,i`` of shell nodes ``i = 0..nn-1`` as one contiguous difference), in
    blocks of :data:`OUT_BLOCK` outputs: ``(n_blocks, nn, OUT_BLOCK)``."""
    nn = lay.nodes_per_half
    if sorted(outputs.node_of_row) != list(range(nn)):
        raise ValueError(f"output rows {outputs.node_of_row} are not one per shell node")
    n_out = outputs.matrix.shape[0]
    columns = np.zeros((nn, -(-n_out // OUT_BLOCK) * OUT_BLOCK))
    columns[outputs.node_of_row, :n_out] = outputs.matrix.T
    return _blocks(columns[None], OUT_BLOCK)[0]


@dataclass
class BatchRecord:
    """Per-step record of a (small) batch, for checks.

    Attributes
    ----------
    temperatures_K : ndarray, shape (n_steps + 1, n_temperatures, n_runs)
        All temperature states in the model's layout at ``t = k dt`` [K].
    heater_command : ndarray, shape (n_steps, n_zones, n_runs)
        Controller commands held over step ``k`` (bool).
    """

    temperatures_K: np.ndarray
    heater_command: np.ndarray


def simulate_batch(
    params: ShellParameters,
    profile: HotShutdownProfile,
    controller: ControllerParameters,
    conditions,
    *,
    duration_s: float = COOLDOWN_S,
    dt_s: float = 60.0,
    input_override: np.ndarray | None = None,
    sensor_faults: SensorFaults | None = None,
    record: bool = False,
    faults=None,
) -> tuple[LoopSummary, BatchRecord | None]:
    """The closed loop of :func:`~turbineshell.core.closed_loop.simulate`, compiled.

    Parameters
    ----------
    params, profile, controller
        As for :func:`simulate`.
    conditions : sequence of PlantConditions
        One per run (runs with equal matrix-relevant conditions share a system).
    duration_s, dt_s : float
        Simulated time and step [s] (whole numbers of steps).
    input_override : ndarray of int, shape (n_zones, n_runs), optional
        1 = relay stuck closed, 0 = stuck open, -1 = none, from ``t = 0``.
    sensor_faults : SensorFaults, optional
        Thermocouple faults, shape ``(n_zones, n_runs)``, with their onsets.
    record : bool
        Keep every step's temperatures and commands (memory ~ n_steps x n_runs x 380 B).
    faults : sequence of FaultSchedule, optional
        One compiled fault schedule per run (:func:`turbineshell.faults.compile_schedule`
        for ``dt_s``; heater and plant faults from ``t = 0``), realised on ``conditions``
        (the runs' base plants) by :func:`turbineshell.faults.batch_columns`: it gives
        the input override and the sensor faults, which must then be left out.

    Returns
    -------
    (LoopSummary, BatchRecord or None)
        ``hold_time_s`` is not tracked (NaN).
    """
    dt_s = check_range("dt_s", dt_s, 1e-3, 1e6)
    n_steps = whole_steps("duration_s", duration_s, dt_s)
    sample_every = whole_steps("sample_period_s", controller.sample_period_s, dt_s)
    if isinstance(conditions, PlantConditions):
        conditions = [conditions]
    conditions = list(conditions)
    if faults is not None:  # the schedules the master and the loop take, one per run
        if input_override is not None or sensor_faults is not None:
            raise ValueError("faults (schedules) replaces input_override and sensor_faults")
        from turbineshell.faults import batch_columns

        columns = batch_columns(faults, conditions, dt_s)
        conditions, input_override = columns.conditions, columns.input_override
        sensor_faults = columns.sensor_faults
    runs, lay, n = len(conditions), StateLayout(params.n_zones_per_half), params.n_zones_per_half
    nt, nz = lay.n_temperatures, lay.n_zones
    override = (np.full((nz, runs), -1) if input_override is None
                else np.broadcast_to(np.asarray(input_override), (nz, runs)))
    defl = DeflectionModel(params)
    outputs = OutputMap(defl, defl.zone_estimate_map(n), controller, lay)
    out_t = _output_blocks(outputs, lay)
    n_st = defl.n_stations
    y_max, y_min = np.empty((runs, n_st)), np.empty((runs, n_st))
    blanket_max, energy = np.empty(runs), np.empty(runs)
    relay_operations, on_steps = np.zeros((runs, nz), np.int64), np.zeros((runs, nz), np.int64)
    fault_kind, detection_s = np.zeros((runs, nz), np.int8), np.full((runs, nz), np.nan)
    rec_t = np.zeros((runs, n_steps + 1 if record else 0, nt))
    rec_cmd = np.zeros((runs, n_steps if record else 0, nz), np.bool_)
    kernel = _kernel(nz, lay.nodes_per_half, n_st, nt, outputs.n_control)
    logic = np.array([controller.accommodation,
                      controller.isolation and params.isolation_contactors])
    faults = SensorFaults.healthy(nz, runs) if sensor_faults is None else sensor_faults
    if faults.mode.shape != (nz, runs):
        raise ValueError(f"sensor_faults has shape {faults.mode.shape}: expected {(nz, runs)}")
    check = _check_operands(controller, nt, nz, outputs)
    sensor_s, residual_max = np.full((runs, nz), np.nan), np.zeros((runs, nz))
    run_major = [np.ascontiguousarray(a.T) for a in (faults.mode, faults.onset_step,
                                                      faults.bias_K, faults.drift_K_per_s)]
    faulty = (faults.mode != 0).any(axis=0)
    for start in range(0, runs, RUNS_PER_PASS):
        part = slice(start, min(start + RUNS_PER_PASS, runs))
        model = ThermalModel(params, conditions[part], gemm_groups=0)
        step_t, heater_t, heater_row = _step_blocks(model, dt_s)
        pass_, on = input_masks(model, override[:, part] == 1, override[:, part] == 0)
        x0 = model.initial_state(profile)
        plant = (step_t, heater_t, model.group_of_run.astype(np.int64),
                 np.ascontiguousarray(pass_.T), np.ascontiguousarray(on.T),
                 np.ascontiguousarray(x0[:nt].T))
        layout = (_zone_starts(lay, n), np.array([lay.upper.start, lay.lower.start]),
                  lay.blankets.start)
        control = (out_t, np.ascontiguousarray(outputs.offset[:, 0]),
                   np.ascontiguousarray(controller.hold_profile_K), controller.mode,
                   0.5 * controller.hysteresis_K, 0.5 * controller.inner_offset_K,
                   controller.reference_min_K, controller.reference_max_K, logic,
                   controller.blanket_limit_K, controller.integral_limit_K)
        results = (y_max[part], y_min[part], blanket_max[part], relay_operations[part],
                   on_steps[part], fault_kind[part], detection_s[part], rec_t[part],
                   rec_cmd[part])
        sensing = (*(a[part] for a in run_major), faulty[part], *check, sensor_s[part],
                   residual_max[part])
        kernel(plant, layout, control, (n_steps, sample_every, dt_s), results, sensing)
        # P dt per step with the heater on [J], per run and zone
        energy[part] = np.einsum("rz,rz->r", heater_row[model.group_of_run], on_steps[part])
    summary = LoopSummary(
        mid_max_m=y_max[:, -1].copy(),
        mid_min_m=y_min[:, -1].copy(),
        abs_max_m=np.maximum(y_max.max(axis=1), -y_min.min(axis=1)),
        relay_operations=relay_operations.T.copy(),
        blanket_max_K=blanket_max,
        heater_energy_J=energy,
        hold_time_s=np.full(runs, np.nan),
        fault_kind=fault_kind.T.copy(),
        detection_time_s=detection_s.T.copy(),
        sensor_time_s=sensor_s.T.copy(),
        residual_max_K=residual_max.T.copy() if controller.sensor_check else None,
    )
    rec = None
    if record:
        rec = BatchRecord(temperatures_K=rec_t.transpose(1, 2, 0),
                          heater_command=rec_cmd.transpose(1, 2, 0))
    return summary, rec


def _check_operands(controller: ControllerParameters, nt: int, nz: int,
                    outputs: OutputMap) -> tuple:
    """The kernel's thermocouple-check operands of ``controller``: whether it checks, the
    observer's matrices and the test's settings (:func:`~turbineshell.core.controller.
    thermocouple_check`, the same design), ``-[K; K_i] E`` (the output map's
    ``reading_rows``) and the open reading."""
    cp = controller
    est_rows = np.ascontiguousarray(outputs.reading_rows)
    n_dist = 0
    if cp.sensor_check:
        d = thermocouple_check(cp).design
        phi, gam, gain, c, x0 = d.phi, d.gamma, d.gain, d.c, d.initial
        n_dist = d.n_states - nt
        if n_dist:  # the kernel steps the disturbances by this structure
            expected, _, _ = with_disturbances(phi[:nt, :nt], gam[:nt], c)
            if not np.array_equal(phi, expected) or gam[nt:].any():
                raise ValueError("the observer's disturbance states are not "
                                 "with_disturbances' structure")
    else:  # unused: shapes only
        phi, gam, gain = np.zeros((nt, nt)), np.zeros((nt, nz + 1)), np.zeros((nt, nz))
        c, x0 = np.zeros(nz, np.int64), np.zeros(nt)
    n_t = phi.shape[0] - n_dist
    # the blocked layouts: [Phi_T | gamma_ambient] by columns, the heater rows, and the
    # gain's transpose in blocks of OUT_BLOCK rows (zero rows pad the last block)
    mt = np.concatenate([phi[:n_t, :n_t].T, gam[None, :n_t, nz]], axis=0)
    heat = np.ascontiguousarray(gam[:n_t, :nz].T)
    n_gb = -(-phi.shape[0] // OUT_BLOCK)
    padded = np.zeros((n_gb * OUT_BLOCK, nz))
    padded[:phi.shape[0]] = gain
    gain_t = np.ascontiguousarray(padded.reshape(n_gb, OUT_BLOCK, nz).transpose(0, 2, 1))
    return (bool(cp.sensor_check), np.ascontiguousarray(phi), np.ascontiguousarray(gam),
            np.ascontiguousarray(gain), np.asarray(c, np.int64), np.ascontiguousarray(x0),
            int(n_dist), np.ascontiguousarray(mt), heat, gain_t,
            np.asarray(cp.residual_threshold_K, float), int(cp.residual_persistence),
            np.asarray(cp.jump_threshold_K, float), float(cp.flatline_K),
            int(cp.flatline_samples), float(cp.reading_min_K),
            float(cp.reading_max_K), est_rows, TC_OPEN_READING_K)


def _step_blocks(model: ThermalModel, dt_s: float):
    """The kernel's step operands of every system of ``model``: ``[Phi | gamma]`` by
    columns and the heater rows of ``Gamma``, both in blocks of :data:`STEP_BLOCK`
    rows, and the heater-energy row ``P dt`` [J] per zone, ``(n_groups, n_zones)``."""
    lay = model.layout
    nt, nz = lay.n_temperatures, lay.n_zones
    phi, gam, gam0 = model.step_matrices(dt_s)
    # The constant 1 (x[nt]) is either past the last row of the product or kept by an
    # identity row, so a step can overwrite the state in place
    rows = -(-nt // STEP_BLOCK) * STEP_BLOCK
    columns = np.zeros((model.n_groups, nt + 1, rows))
    columns[:, :nt, :nt] = phi[:, :nt, :nt].transpose(0, 2, 1)
    columns[:, nt, :nt] = gam0[:, :nt]
    if nt < rows:
        columns[:, nt, nt] = 1.0
    heater_rows = np.zeros((model.n_groups, nz, rows))
    heater_rows[:, :, :nt] = gam[:, :nt].transpose(0, 2, 1)
    return (_blocks(columns, STEP_BLOCK), _blocks(heater_rows, STEP_BLOCK),
            gam[:, lay.heater_energy, :])


if __name__ == "__main__":  # regenerate the products module
    from pathlib import Path

    Path(_products.__file__).write_text(generated_products())
