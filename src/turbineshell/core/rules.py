r"""The control rules of the cascaded controller, each written once.

Every rule is an expression of arithmetic and comparisons, so the same function
works on numpy arrays (the in-process loop and the thermocouple model, which
vectorise over runs), on Python scalars (the controller's sample,
:mod:`turbineshell.core.sample`, run by the controller FMU and the loop) and on
scalars inside the compiled campaign kernel (numba compiles these very
functions, :mod:`turbineshell.batch`); the two that clip (:func:`reference_pair`,
:func:`integral_update`) use the builtin ``min`` / ``max`` and take scalars only.
Booleans are negated with ``^ True`` (``~`` is a bit flip on Python's scalar
``bool``). No rule calls another: numba compiles each on its own. The measurement
noise (:func:`noise_normal`) is a counter-based stream in unsigned 64-bit integers,
through numpy's ufuncs (which wrap on overflow on arrays and scalars alike, as numba's
integers do), so that the three engines draw the same number for a run, step and
thermocouple. The order in
which a sample applies them is written once too, in :mod:`turbineshell.core.sample`.

Zone ``z`` of station ``j``: upper zone ``j``, lower zone ``n + j`` (zones
1..n upper from the turbine end, n+1..2n lower; 17 under 7 for n = 10).
"""

from __future__ import annotations

import numpy as np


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


def blanket_implausible(blanket_K, reading_min_K, reading_max_K, flat_count, flat_samples,
                        started, rise_K, rise_min_K):
    """The blanket thermocouple cannot be read as its blanket: outside the plausible range
    (an open circuit reads up-scale), frozen for ``flat_samples`` samples running, or
    risen by less than ``rise_min_K`` over a sample its heater has just started drawing
    (a heated blanket rises by about ``(P / G_c)(1 - exp(-T G_c / C_b))``, 83 K in a
    60 s sample). The cutout then fails safe: the heater is held off
    (``FAULT_BLANKET``).

    Parameters
    ----------
    blanket_K : ndarray
        Blanket thermocouple readings [K].
    reading_min_K, reading_max_K : float
        Plausible range [K].
    flat_count : ndarray of int
        Samples running the reading has not moved (:func:`flatline_count`).
    flat_samples : int
        Samples unmoved that make it implausible.
    started : ndarray of bool
        The heater drew power over the last step and not at the sample before.
    rise_K : ndarray
        The reading's change over the last sample [K] (NaN: unknown).
    rise_min_K : float
        Least rise of a blanket whose heater has just started [K].
    """
    return ((blanket_K < reading_min_K) | (blanket_K > reading_max_K)
            | (flat_count >= flat_samples) | (started & (rise_K < rise_min_K)))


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


def proof_due(unread_samples, proof_samples):
    """A proof test of the zone's thermocouples is due: its heater has drawn power for
    ``proof_samples`` samples or more since its blanket last read relaxed (0: no proof
    tests), and the controller holds it off until the blanket relaxes (the
    relaxed-blanket test then reads it, ``sample.observer_test``).

    Parameters
    ----------
    unread_samples : ndarray of int
        Samples drawn since the zone's blanket last read relaxed (:func:`proof_unread`).
    proof_samples : int
        The proof interval in samples drawn (``ControllerParameters.proof_samples``).
    """
    return (proof_samples > 0) & (unread_samples >= proof_samples)


def proof_unread(unread_samples, relaxed, drawing, off_samples, settled, persistence,
                 proof_samples, max_off_samples):
    """Samples the zone's heater has drawn power since its blanket last read relaxed,
    after this sample: 0 where it has read relaxed ``persistence`` samples running in this
    off period (what the relaxed-blanket test needs to flag), else one more where it
    drew; 0 too where a proof test (:func:`proof_due`) has held the heater off longer
    than ``max_off_samples + persistence`` without that (the blanket settled late or not
    at all: an air gap), so that the next is due a full interval later. Counting what the
    heater drew, not the time, spares the zones that rest often enough by themselves and
    tests first the heater the controller keeps on (a thermocouple drifting low reads
    the zone ever colder).

    Parameters
    ----------
    unread_samples : ndarray of int
        The value of the sample before.
    relaxed : ndarray of bool
        The zone's blanket reads relaxed at this sample.
    drawing : ndarray of bool
        The heater power feedback over the last step.
    off_samples : ndarray of int
        Samples the heater has drawn no power, running.
    settled : ndarray of int
        When the blanket settled in this off period (``blanket_settled``; 0: not).
    persistence : int
        Relaxed samples running that the relaxed-blanket test flags on.
    proof_samples : int
        The proof interval in samples drawn (0: none).
    max_off_samples : int
        The most samples off at which a blanket that settles counts as relaxed.
    """
    read = relaxed & (off_samples - settled + 1 >= persistence)
    unread = (unread_samples + drawing) * (read ^ True)
    spent = (proof_samples > 0) & (unread >= proof_samples) \
        & (off_samples > max_off_samples + persistence)
    return unread * (spent ^ True)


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
    base_K : float
        The reference before the correction [K].
    correction_K : float
        The outer loop's correction ``c`` [K].
    upper_out, lower_out : bool
        The station's zones out of the allocation.
    ref_min_K, ref_max_K : float
        Limits of a reference [K].
    """
    upper = base_K + (1.0 + lower_out) * correction_K
    lower = base_K - (1.0 + upper_out) * correction_K
    return (min(max(upper, ref_min_K), ref_max_K), min(max(lower, ref_min_K), ref_max_K))


def committed_temperature(t_zone_K, t_blanket_K, blanket_share, rise_limit_K, gain,
                          ahead, pending, pulse_K, decay):
    """The temperature a zone is heading for with the heat already committed to it [K]:
    its reading plus ``gain`` times the heat its blanket holds above (or below) the
    element, as a temperature of the element; ``ahead``, the same one sample later,
    with a command sent but not yet applied (``pending``: a master that delivers
    commands one step late) acting over that sample.

    The blanket's heat is ``C_b (T_b - T)``, the element's share of it ``C_b / C_e``; the
    difference ``D = T_b - T`` is bounded by ``rise_limit_K``, the most a healthy blanket
    rises over its element at full power (``P / G_c``), so that a blanket behind an air
    gap, which passes little of its heat on, or a failed blanket thermocouple, counts no
    more than a healthy blanket can hold. One sample ahead, the pair's energy grows by
    the pulse, ``T + s D`` by ``pulse_K``, and ``D`` relaxes to ``decay D`` plus
    ``(1 - decay)`` of the full-power rise if heated (``decay = exp(-T / tau_b)``); the
    committed temperature of that state is ``T + s D + pulse + (gain - 1) s D'``.
    Scalars only (the builtin ``min`` / ``max``).

    Parameters
    ----------
    t_zone_K : float
        The zone reading used [K].
    t_blanket_K : float
        The blanket thermocouple [K].
    blanket_share : float
        Blanket over element heat capacity ``s = C_b / C_e`` [-].
    rise_limit_K : float
        Bound of ``|T_b - T|``, the full-power rise ``P / G_c`` [K].
    gain : float
        How much of the blanket's heat counts [-] (0: none, the element's own
        temperature; 1: all of it).
    ahead : bool
        One sample ahead (the commands arrive one step late).
    pending : bool
        The command acting over that sample: heater on.
    pulse_K : float
        What one sample period of heater power adds to the pair, ``P T / C_e`` [K].
    decay : float
        What remains of a blanket's rise over its element after one sample [-].
    """
    held = min(max(t_blanket_K - t_zone_K, -rise_limit_K), rise_limit_K)
    if not ahead:
        return t_zone_K + gain * blanket_share * held
    later = decay * held + (1.0 - decay) * pending * rise_limit_K
    return (t_zone_K + blanket_share * held + pending * pulse_K
            + (gain - 1.0) * blanket_share * later)


def latency_vote(command_held, command_before, drawing):
    """What one zone's power feedback says about the command latency: ``+1`` when it
    followed the command of the last sample (the commands reach the plant in the step
    they are computed for: Gauss-Seidel), ``-1`` when it followed the one before (one
    step late: Jacobi), 0 when the two commands agree and it cannot tell (ints, the
    shape of the inputs).

    Parameters
    ----------
    command_held, command_before : ndarray of bool
        The commands of the last sample and of the sample before.
    drawing : ndarray of bool
        Power feedback over the last step.
    """
    differ = command_held ^ command_before
    return differ * ((drawing == command_held) * 1 - (drawing == command_before) * 1)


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
    integral_K : float
        The integral before [K].
    rate_K_per_s : float
        Its rate (gain times error) [K/s].
    period_s : float
        Sample period [s].
    can_raise, can_lower : bool
        Authority of the station (:func:`can_raise_differential`).
    limit_K : float
        Bound of the integral [K].
    """
    step = rate_K_per_s * period_s
    allowed = ((step > 0.0) & can_raise) | ((step < 0.0) & can_lower)
    return min(max(integral_K + step * allowed, -limit_K), limit_K)


def allocation_share(gradient, leverage_squares, gain):
    """A station's share of the outer loop under lost authority: the step ``gain g_k /
    sum q`` down the weighted squared deflection errors (``g_k`` their descent in this
    station's differential, ``q`` the stations' weighted squared leverage summed over
    those that can move their differential in their ``g``'s direction). With the
    mid-span's error alone (``g_k = l_k e``, ``q = l^2``) it is the least-norm correction
    that moves the estimated mid-span by ``gain e`` [K, or K/s for a rate gain].

    Parameters
    ----------
    gradient : float
        ``g_k`` [m^2/K].
    leverage_squares : float
        ``sum q`` over the stations that share [m^2/K^2].
    gain : float
        The loop gain [-] (proportional part) or [1/s] (integral rate).
    """
    return gain * gradient / leverage_squares


#: The counter hash's constants (SplitMix64's finaliser, Steele, Lea and Flood 2014; the
#: counter's multipliers odd 64-bit constants): every draw is a pure function of its
#: seed, step and thermocouple.
_NOISE_WEYL = np.uint64(0x9E3779B97F4A7C15)
_NOISE_MIX = (np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB))
_NOISE_KEYS = (np.uint64(0xD1B54A32D192ED03), np.uint64(0xABC98388FB8FAC03),
               np.uint64(0x8CB92BA72F3D8DD7))
_SHIFTS = tuple(np.uint64(v) for v in (16, 27, 30, 31, 32, 48))
_LOW16 = np.uint64(0xFFFF)


def noise_normal(seed, step, channel):
    """A standard-normal-like draw, the same in numpy and numba for the same integers: the
    counter ``(seed, step, channel)`` hashed to 64 bits (SplitMix64's finaliser), its four
    16-bit quarters summed (Irwin-Hall of 4 uniforms, mean 0, variance 1, bounded by
    +-sqrt(12) = +-3.46; within 0.3 % of the normal's 2-sigma tail).

    Parameters
    ----------
    seed : int or ndarray of int
        The run's seed (>= 0).
    step : int or ndarray of int
        Communication step (>= 0).
    channel : int or ndarray of int
        The thermocouple: zone 1..2n as 0..2n-1, their blankets' as 2n..4n-1.
    """
    mul, add, xor, shr, band = (np.multiply, np.add, np.bitwise_xor, np.right_shift,
                                np.bitwise_and)
    s16, s27, s30, s31, s32, s48 = _SHIFTS
    x = add(add(add(mul(np.uint64(seed), _NOISE_KEYS[0]), mul(np.uint64(step), _NOISE_KEYS[1])),
                mul(np.uint64(channel), _NOISE_KEYS[2])), _NOISE_WEYL)
    x = mul(xor(x, shr(x, s30)), _NOISE_MIX[0])
    x = mul(xor(x, shr(x, s27)), _NOISE_MIX[1])
    x = xor(x, shr(x, s31))
    quarters = add(add(band(x, _LOW16), band(shr(x, s16), _LOW16)),
                   add(band(shr(x, s32), _LOW16), shr(x, s48)))
    return (quarters * 1.0 - 131070.0) * (1.7320508075688772 / 65536.0)


def transmitted(signal_K, mode, elapsed_s, draw, sigma_K, resolution_K):
    """What a thermocouple's transmitter passes on [K]: its signal
    (:func:`thermocouple_reading`) plus ``sigma_K`` times the draw (:func:`noise_normal`),
    rounded to the nearest multiple of ``resolution_K`` (0: not quantised; halves round
    up), except where the fault is downstream of the noise: an open circuit drives the
    output to full scale, and a stuck output repeats the reading it froze at (which the
    caller takes as this function's value at the onset step, healthy).

    Parameters
    ----------
    signal_K : ndarray
        The thermocouple's signal [K] (:func:`thermocouple_reading`).
    mode : ndarray of int
        Thermocouple modes (:mod:`turbineshell.core.sensors`).
    elapsed_s : ndarray
        Time since the fault's onset [s] (negative before).
    draw : ndarray
        The draw of this reading [-].
    sigma_K : float
        Noise standard deviation [K].
    resolution_K : float
        Quantisation step [K] (0: none).
    """
    noisy = signal_K + sigma_K * draw
    step = resolution_K + (resolution_K == 0.0)  # 1 where unquantised: no division by 0
    scaled = noisy / step + 0.5
    noisy = noisy + (resolution_K > 0.0) * (step * (scaled - scaled % 1.0) - noisy)
    exact = (elapsed_s >= 0.0) * ((mode == 1) | (mode == 2))
    return noisy + exact * (signal_K - noisy)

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
    return (count + 1) * (abs(residual_K) > threshold_K)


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
    return (count + 1) * (abs(reading_K - previous_K) <= tolerance_K)


def blanket_settled(settled, off_samples, moved_K, min_off_samples, settle_K):
    """When a zone's blanket settled onto its element in the present off period: the
    count of samples off at the first sample it moved by less than ``settle_K[0]``
    against its element, at least ``min_off_samples`` after its heater stopped drawing,
    kept while it moves by less than ``settle_K[1]`` (0: not settled, or heated since). A
    healthy blanket (time constant ``C_b / G_c``, 90 s) settles a few samples after a
    pulse; one behind an air gap cools for half an hour and settles late, if at all: the
    caller takes only early settling as relaxed. Through noisy transmitters the two
    differ: entering takes a move a still blanket's noise exceeds rarely (a miss costs a
    reading), staying one it never exceeds (a long rest would otherwise end in a late
    settling at the first such move and never read again).

    Parameters
    ----------
    settled : ndarray of int
        The value of the sample before.
    off_samples : ndarray of int
        Samples the heater has drawn no power, running (0: drawing).
    moved_K : ndarray
        How far the blanket thermocouple moved over the last sample against the zone's
        reading [K] (NaN: unknown).
    min_off_samples : int
        Samples off before a blanket may count as settled [-].
    settle_K : tuple of float
        Largest move against its element over one sample of a blanket that settles, and
        of one that stays settled [K].
    """
    still = moved_K < settle_K[1]
    first = (settled == 0) & (off_samples >= min_off_samples) & (moved_K < settle_K[0])
    return (settled * ((settled > 0) & still) + off_samples * first) * (off_samples > 0)


def relaxed_share(reading_K, blanket_K, ambient_K):
    """What of its element's rise over ambient a relaxed blanket loses to ambient,
    ``s = (T - T_b) / (T - T_amb)`` [-]: a constant of the zone (its contact and loss
    conductances, ``G_amb / (G_c + G_amb)``) while the thermocouple reads true.

    Parameters
    ----------
    reading_K, blanket_K : ndarray
        The zone and blanket thermocouples [K].
    ambient_K : float
        Ambient temperature [K].
    """
    return (reading_K - blanket_K) / (reading_K - ambient_K)


def relaxed_mismatch(reading_K, blanket_K, share, ambient_K):
    """The relaxed blanket's reading less what the zone thermocouple and the zone's
    learnt share predict it to be, ``T_b - (T - s (T - T_amb))`` [K]: minus the zone
    thermocouple's error since the share was learnt (a thermocouple drifting up by
    ``delta`` gives about ``-delta``).

    Parameters
    ----------
    reading_K, blanket_K : ndarray
        The zone and blanket thermocouples [K].
    share : ndarray
        The learnt share (:func:`relaxed_share`) [-].
    ambient_K : float
        Ambient temperature [K].
    """
    return blanket_K - (reading_K - share * (reading_K - ambient_K))


def relaxed_element(blanket_K, share, ambient_K):
    """The element temperature a relaxed blanket reads, ``(T_b - s T_amb) / (1 - s)``
    [K] (:func:`relaxed_share` solved for ``T``): the zone's measurement once its own
    thermocouple is found drifting.

    Parameters
    ----------
    blanket_K : ndarray
        The blanket thermocouple [K].
    share : ndarray
        The zone's learnt share (:func:`relaxed_share`) [-].
    ambient_K : float
        Ambient temperature [K].
    """
    return (blanket_K - share * ambient_K) / (1.0 - share)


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
            | (abs(residual_K - previous_residual_K) > jump_K)
            | (flat_count >= flat_samples)
            | (reading_K < reading_min_K) | (reading_K > reading_max_K))
