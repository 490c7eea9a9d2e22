r"""The control rules of the cascaded controller, each written once.

Every rule is an expression of arithmetic, comparisons and ``np.minimum`` /
``np.maximum`` only, so the same function works on numpy arrays (the
controller FMU and the in-process loop, which vectorise over runs) and on
scalars inside the compiled campaign kernel (numba compiles these very
functions, :mod:`turbineshell.batch`). Booleans are negated with ``^ True``
(``~`` is a bit flip on Python's scalar ``bool``). No rule calls another: numba
compiles each on its own.

Two functions compose them into the controller's sample (:func:`controller_sample`)
and the thermocouple check's test (:func:`observer_test`), written once over per-zone
arrays: a loop over the stations (or zones) whose body is made of the rules, each
result written into its state array in place. The kernel calls them on one run's
arrays, ``(2 n,)`` and ``(n,)``, whose elements are scalars; the controller and the
observer (:mod:`turbineshell.core.controller`, :mod:`turbineshell.core.observer`)
call them as plain Python on views ``(2, n, n_runs)`` and ``(1, n, n_runs)`` of
their ``(2 n, n_runs)`` and ``(n, n_runs)`` arrays: one "station" whose elements are
whole halves, so the same body runs vectorised. numba compiles them with the
compiled rules as their globals (:mod:`turbineshell.batch`); this module does not
import numba (the FMUs do not carry it).

Zone ``z`` of station ``j``: upper zone ``j``, lower zone ``n + j`` (zones
1..n upper from the turbine end, n+1..2n lower; 17 under 7 for n = 10).
"""

from __future__ import annotations

import numpy as np

#: Latched heater fault of a zone: none, failed open, relay stuck closed.
FAULT_NONE, FAULT_FAILED, FAULT_STUCK = 0, 1, 2


def relay(on, t_zone_K, ref_K, half_band_K):
    """One relay execution: on below ``ref - band/2``, off above ``ref + band/2``,
    unchanged between (bools, the shape of ``on``).

    Parameters
    ----------
    on : ndarray of bool
        The relay's state before.
    t_zone_K : ndarray
        Zone temperature [K].
    ref_K : ndarray
        Reference [K].
    half_band_K : float or ndarray
        Half the hysteresis band [K].
    """
    error = t_zone_K - ref_K
    return (error < -half_band_K) | ((error <= half_band_K) & on)


def effective_heater(command, working, stuck_closed, isolated):
    """Whether a heater is energised: its relay's command through a working heater,
    or a relay stuck closed, and in either case its isolation contactor closed
    (the contactor is in series with the relay; ``isolated`` = contactor open).

    The in-process loop and the kernel pass masks with the input overrides folded
    in (``working`` without the forced-off zones, ``stuck_closed`` with the
    forced-on ones), so this one rule covers plant faults and overrides alike.

    Parameters
    ----------
    command : ndarray of bool
        The relay commands.
    working : ndarray of bool
        Heaters not failed.
    stuck_closed : ndarray of bool
        Relays stuck closed.
    isolated : ndarray of bool
        Isolation contactors open.
    """
    return ((command & working) | stuck_closed) & (isolated ^ True)


def blanket_permits(t_blanket_K, limit_K):
    """The blanket's over-temperature cutout lets its heater run: the blanket
    thermocouple reads below the limit [K].

    Parameters
    ----------
    t_blanket_K : ndarray
        Blanket thermocouple readings [K].
    limit_K : float
        Cutout limit [K].
    """
    return t_blanket_K < limit_K


def zone_command(relay_on, permitted, out_of_allocation):
    """What the controller sends to a zone's relay: the relay's decision, unless the
    blanket cutout holds it off or the zone has left the allocation.

    Parameters
    ----------
    relay_on : ndarray of bool
        The relay's decision (:func:`relay`).
    permitted : ndarray of bool
        The blanket cutout's permission (:func:`blanket_permits`).
    out_of_allocation : ndarray of bool
        Zones with a latched heater fault.
    """
    return relay_on & permitted & (out_of_allocation ^ True)


def feedback_failed(command_held, command_before, drawing):
    """A heater commanded on at the last two samples that drew no power over the last
    step: failed open (or its relay will not close).

    Two samples, so that a master that delivers the commands one step late (libcosim's
    Jacobi exchange) does not read a relay that has just switched as a fault.

    Parameters
    ----------
    command_held : ndarray of bool
        The command of the last sample.
    command_before : ndarray of bool
        The command of the sample before.
    drawing : ndarray of bool
        Power feedback over the last step.
    """
    return command_held & command_before & (drawing ^ True)


def feedback_stuck(command_held, command_before, drawing):
    """A heater commanded off at the last two samples that drew power over the last
    step: relay stuck closed (see :func:`feedback_failed`).

    Parameters
    ----------
    command_held, command_before, drawing : ndarray of bool
        As for :func:`feedback_failed`.
    """
    return (command_held ^ True) & (command_before ^ True) & drawing


def reference_pair(base_K, correction_K, upper_out, lower_out, ref_min_K, ref_max_K):
    """``(ref_upper, ref_lower)`` of a station [K].

    The correction is added to the upper zone and subtracted from the lower one,
    a demanded differential ``T_u - T_l`` of ``2 c``. A zone that left the
    allocation (``*_out``: a latched heater fault) hands its share to the other
    zone of the station, which then carries the whole ``2 c``.

    Parameters
    ----------
    base_K : ndarray
        The reference before the correction [K].
    correction_K : ndarray
        The outer loop's correction ``c`` [K].
    upper_out, lower_out : ndarray of bool
        The station's zones out of the allocation.
    ref_min_K, ref_max_K : float
        Limits of a reference [K].
    """
    upper = base_K + (1.0 + lower_out) * correction_K
    lower = base_K - (1.0 + upper_out) * correction_K
    return (np.minimum(np.maximum(upper, ref_min_K), ref_max_K),
            np.minimum(np.maximum(lower, ref_min_K), ref_max_K))


def can_raise_differential(ref_upper_K, t_lower_K, ref_lower_K, upper_out, lower_out,
                           ref_max_K, half_band_K):
    """Whether station ``j`` can still raise ``T_u - T_l``: its upper zone can be
    heated more (in the allocation, reference below its limit) or its lower zone
    heated less (in the allocation and regulating, i.e. not already cooling freely
    above its band).

    Parameters
    ----------
    ref_upper_K : ndarray
        Upper zone's reference [K].
    t_lower_K : ndarray
        Lower zone's temperature [K].
    ref_lower_K : ndarray
        Lower zone's reference [K].
    upper_out, lower_out : ndarray of bool
        The station's zones out of the allocation.
    ref_max_K : float
        Upper limit of a reference [K].
    half_band_K : float or ndarray
        Half the relay band [K].
    """
    upper_can_heat = (upper_out ^ True) & (ref_upper_K < ref_max_K)
    lower_can_cool = (lower_out ^ True) & (t_lower_K <= ref_lower_K + half_band_K)
    return upper_can_heat | lower_can_cool


def integral_update(integral_K, rate_K_per_s, period_s, can_raise, can_lower, limit_K):
    """Integral of the outer loop after one sample [K], with anti-windup.

    The integral moves by ``rate * period`` only in a direction in which the
    station still has authority (``can_raise`` for a positive step, i.e. a larger
    demanded ``T_u - T_l``; ``can_lower`` for a negative one), so a saturated or
    heat-starved station does not wind up; it is also kept within ``+-limit``.

    Parameters
    ----------
    integral_K : ndarray
        The integral before [K].
    rate_K_per_s : ndarray
        Its rate (gain times error) [K/s].
    period_s : float
        Sample period [s].
    can_raise, can_lower : ndarray of bool
        Authority of the station (:func:`can_raise_differential`).
    limit_K : float
        Bound of the integral [K].
    """
    step = rate_K_per_s * period_s
    allowed = ((step > 0.0) & can_raise) | ((step < 0.0) & can_lower)
    return np.minimum(np.maximum(integral_K + step * allowed, -limit_K), limit_K)


def thermocouple_reading(true_K, mode, elapsed_s, frozen_K, bias_K, drift_K_per_s,
                         open_K):
    """What a zone thermocouple reads [K] (the shape of ``true_K``).

    ``mode`` (:mod:`turbineshell.core.sensors`): 0 healthy, 1 open circuit (reads
    ``open_K``, up-scale burnout), 2 stuck (reads ``frozen_K``, its reading at the
    onset), 3 offset (reads ``true + bias + drift * elapsed``). The fault acts from
    its onset on (``elapsed_s >= 0``, the time since the onset [s]).

    Parameters
    ----------
    true_K : ndarray
        Zone temperatures [K].
    mode : ndarray of int
        Thermocouple modes.
    elapsed_s : ndarray
        Time since the onset [s] (negative before).
    frozen_K : ndarray
        Readings at the onset [K].
    bias_K : ndarray
        Offset [K].
    drift_K_per_s : ndarray
        Drift of the offset [K/s].
    open_K : float
        Reading of an open circuit [K].
    """
    fault = ((mode == 1) * (open_K - true_K) + (mode == 2) * (frozen_K - true_K)
             + (mode == 3) * (bias_K + drift_K_per_s * elapsed_s))
    return true_K + (elapsed_s >= 0.0) * fault


def residual_count(count, residual_K, threshold_K):
    """Consecutive samples a thermocouple's residual has been over its threshold.

    Parameters
    ----------
    count : ndarray of int
        The count before.
    residual_K : ndarray
        Residuals of this sample [K].
    threshold_K : ndarray
        Thresholds [K].
    """
    return (count + 1) * (np.abs(residual_K) > threshold_K)


def flatline_count(count, reading_K, previous_K, tolerance_K):
    """Consecutive samples a thermocouple's reading has moved by no more than
    ``tolerance_K`` from the sample before (a live signal always moves a little).

    Parameters
    ----------
    count : ndarray of int
        The count before.
    reading_K, previous_K : ndarray
        Readings of this sample and the one before [K].
    tolerance_K : float
        Largest move of a frozen reading [K].
    """
    return (count + 1) * (np.abs(reading_K - previous_K) <= tolerance_K)


def sensor_flag(flagged, count, persistence, residual_K, previous_residual_K, jump_K,
                flat_count, flat_samples, reading_K, reading_min_K, reading_max_K):
    """A thermocouple's latched fault flag after one sample: already flagged, over its
    residual threshold ``persistence`` samples running, its residual jumped by more
    than ``jump_K`` since the last sample, frozen for ``flat_samples`` samples running,
    or reading outside the plausible range.

    Parameters
    ----------
    flagged : ndarray of bool
        The flags before.
    count : ndarray of int
        Residual count (:func:`residual_count`).
    persistence : int
        Samples over the threshold that flag.
    residual_K, previous_residual_K : ndarray
        Residuals of this sample and the one before [K].
    jump_K : ndarray
        Largest residual change that does not flag [K].
    flat_count : ndarray of int
        Flatline count (:func:`flatline_count`).
    flat_samples : int
        Flatline samples that flag.
    reading_K : ndarray
        Readings [K].
    reading_min_K, reading_max_K : float
        Plausible range [K].
    """
    return (flagged | (count >= persistence)
            | (np.abs(residual_K - previous_residual_K) > jump_K)
            | (flat_count >= flat_samples)
            | (reading_K < reading_min_K) | (reading_K > reading_max_K))


def controller_sample(cmd, before, kind, latched, isolate, refs, cooled, base, integral,
                      used, blanket_K, drawing, tc_flagged, hold_K, correction_K, rate_K_per_s,
                      running, accommodating, isolating, integrating, half_band_K,
                      ref_min_K, ref_max_K, blanket_limit_K, period_s, integral_limit_K):
    """One sample of the cascaded controller, its states updated in place.

    In order: the running minimum of each station's cooler zone and the base
    reference ``max(cooled, hold)``; then (``running``: not ``MODE_OFF``) the heater
    faults the power feedback contradicts, latched (``accommodating``; the contactor
    of a stuck relay opened when ``isolating``); the references (:func:`reference_pair`,
    a zone out of the allocation when it has a latched heater or thermocouple fault);
    the relays through the blanket cutout (:func:`zone_command`); the outer loop's
    integral (``integrating``, :func:`integral_update`). Not ``running``: every
    command off, the references at ``ref_min_K``.

    Zone arrays have ``2 n`` entries on the first axis (upper zones, then lower ones),
    station arrays ``n``; any further axes are elementwise (see the module docstring).

    Parameters
    ----------
    cmd : ndarray of bool
        Zone commands: those held (in), this sample's (out).
    before : ndarray of bool
        The commands of the sample before the held ones (in), the held ones (out).
    kind : ndarray of int
        Latched heater fault per zone (``FAULT_*``), updated.
    latched : ndarray of bool
        Out: the zones latched at this sample (written when ``accommodating``).
    isolate : ndarray of bool
        Isolation contactor open per zone, updated when ``isolating``.
    refs : ndarray
        Out: zone references [K].
    cooled : ndarray
        Per station: lowest reading of its cooler zone so far [K], updated.
    base : ndarray
        Out, per station: the base reference [K].
    integral : ndarray
        Per station: the outer loop's integral [K], updated when ``integrating``.
    used : ndarray
        The zone readings the controller uses (suspect thermocouples replaced) [K].
    blanket_K : ndarray
        Blanket thermocouples [K].
    drawing : ndarray of bool
        Power feedback over the last step.
    tc_flagged : ndarray of bool
        Zones with a flagged thermocouple.
    hold_K : ndarray
        Per station: the hold profile [K].
    correction_K : ndarray
        Per station: what the references add to (upper) and subtract from (lower) the
        base, the integral included [K].
    rate_K_per_s : ndarray
        Per station: the integral's rate [K/s] (read when ``integrating``).
    running, accommodating, isolating, integrating : bool
        Not ``MODE_OFF``; latch the heater faults; open the contactors of stuck relays;
        update the integral.
    half_band_K : float
        Half the relay band [K].
    ref_min_K, ref_max_K : float
        Limits of a reference [K].
    blanket_limit_K : float
        Blanket cutout limit [K].
    period_s : float
        Sample period [s].
    integral_limit_K : float
        Bound of the integral [K].
    """
    n = cooled.shape[0]
    for j in range(n):
        cooled[j] = np.minimum(cooled[j], np.minimum(used[j], used[n + j]))
        base[j] = np.maximum(cooled[j], hold_K[j])
    if not running:
        for z in range(2 * n):
            cmd[z] = False
            refs[z] = ref_min_K
        return
    if accommodating:
        for z in range(2 * n):
            fresh = kind[z] == FAULT_NONE
            failed = feedback_failed(cmd[z], before[z], drawing[z]) & fresh
            stuck = feedback_stuck(cmd[z], before[z], drawing[z]) & fresh
            kind[z] = kind[z] + failed * FAULT_FAILED + stuck * FAULT_STUCK
            latched[z] = failed | stuck
            if isolating:
                isolate[z] = kind[z] == FAULT_STUCK
    for j in range(n):
        refs[j], refs[n + j] = reference_pair(
            base[j], correction_K[j], (kind[j] != FAULT_NONE) | tc_flagged[j],
            (kind[n + j] != FAULT_NONE) | tc_flagged[n + j], ref_min_K, ref_max_K)
    for z in range(2 * n):
        before[z] = cmd[z]
        cmd[z] = zone_command(relay(cmd[z], used[z], refs[z], half_band_K),
                              blanket_permits(blanket_K[z], blanket_limit_K),
                              (kind[z] != FAULT_NONE) | tc_flagged[z])
    if integrating:
        for j in range(n):
            out_u = (kind[j] != FAULT_NONE) | tc_flagged[j]
            out_l = (kind[n + j] != FAULT_NONE) | tc_flagged[n + j]
            can_raise = can_raise_differential(refs[j], used[n + j], refs[n + j], out_u,
                                               out_l, ref_max_K, half_band_K)
            can_lower = can_raise_differential(refs[n + j], used[j], refs[j], out_l, out_u,
                                               ref_max_K, half_band_K)
            integral[j] = integral_update(integral[j], rate_K_per_s[j], period_s, can_raise,
                                          can_lower, integral_limit_K)


def observer_test(readings_K, predicted_K, residual_K, residual_max_K, jump_max_K, over,
                  flat, previous_K, flagged, fresh, suspect, innovation_K, thresholds_K,
                  persistence, jumps_K, flatline_K, flatline_samples, reading_min_K,
                  reading_max_K):
    """The thermocouple check's test of one sample, its states updated in place: each
    residual (the innovation ``reading - prediction``), its largest magnitude and jump
    so far, the residual and flatline counts, the latched flags (:func:`sensor_flag`),
    the suspects (flagged, over the threshold or unmoved: the estimate stands in for
    them) and the gated innovations that update the estimate.

    Arrays have one entry per thermocouple on the first axis; any further axes are
    elementwise (see the module docstring).

    Parameters
    ----------
    readings_K, predicted_K : ndarray
        The readings and the observer's prediction of them [K].
    residual_K : ndarray
        The residuals: of the last sample (in), of this one (out) [K].
    residual_max_K, jump_max_K : ndarray
        Largest ``|residual|`` and largest change of it so far [K], updated.
    over, flat : ndarray of int
        Residual and flatline counts, updated.
    previous_K : ndarray
        The readings of the last sample (in), of this one (out) [K].
    flagged : ndarray of bool
        Latched flags, updated.
    fresh : ndarray of bool
        Out: flagged at this sample.
    suspect : ndarray of bool
        Out: not used to update the estimate, replaced by it.
    innovation_K : ndarray
        Out: the residuals, zero for the suspects [K].
    thresholds_K : ndarray
        Level thresholds [K].
    persistence : int
        Samples over the threshold that flag.
    jumps_K : ndarray
        Largest residual change that does not flag [K].
    flatline_K : float
        Largest move of a frozen reading [K].
    flatline_samples : int
        Flatline samples that flag.
    reading_min_K, reading_max_K : float
        Plausible range [K].
    """
    for z in range(readings_K.shape[0]):
        e = readings_K[z] - predicted_K[z]
        residual_max_K[z] = np.maximum(residual_max_K[z], np.abs(e))
        jump_max_K[z] = np.maximum(jump_max_K[z], np.abs(e - residual_K[z]))
        over[z] = residual_count(over[z], e, thresholds_K[z])
        flat[z] = flatline_count(flat[z], readings_K[z], previous_K[z], flatline_K)
        previous_K[z] = readings_K[z]
        flag = sensor_flag(flagged[z], over[z], persistence, e, residual_K[z], jumps_K[z],
                           flat[z], flatline_samples, readings_K[z], reading_min_K,
                           reading_max_K)
        residual_K[z] = e
        fresh[z] = flag & (flagged[z] ^ True)
        flagged[z] = flag
        suspect[z] = flag | (over[z] > 0) | (flat[z] > 0)
        innovation_K[z] = e * (suspect[z] ^ True)
