"""The fault grammar: parse, format, help and error excerpts.

Grammar (one fault per ``--fault``, several allowed)::

    KIND:ARGS[@ONSET]

    failed:Z            heater Z failed open (no power)           plant parameter heater_failed_Z
    stuck_on:Z          relay Z stuck closed (full power)         input override heater_cmd_Z = on
    stuck_off:Z         relay Z stuck open (no power)             input override heater_cmd_Z = off
    airgap:Z[:FACTOR]   blanket Z out of spec, contact resistance plant parameter
                        x FACTOR (default 20)                       contact_resistance_factor_Z
    loss_lower:FACTOR   heat losses of the lower half x FACTOR    plant parameter loss_lower_factor
    loss_upper:FACTOR   heat losses of the upper half x FACTOR    plant parameter loss_upper_factor
    tc_open:Z           thermocouple Z open circuit: reads        sensor override of T_zone_Z
                        up-scale, 1200 degC (burnout detection)    (controller and estimator)
    tc_stuck:Z          thermocouple Z frozen at its reading at   sensor override
                        the onset
    tc_bias:Z:KELVIN    thermocouple Z reads KELVIN too high      sensor override
    tc_drift:Z:K_PER_H  thermocouple Z error grows by K_PER_H     sensor override
                        kelvin per hour from the onset
    btc_open:Z          blanket thermocouple Z open circuit       sensor override of T_blanket_Z
    btc_stuck:Z         blanket thermocouple Z frozen             sensor override
    btc_bias:Z:KELVIN   blanket thermocouple Z reads KELVIN high  sensor override

``Z`` is a zone 1..20 (1-10 upper half from the turbine end, 11-20 lower half,
17 under 7) or a comma list (``failed:15,16``), written in ASCII digits (as every
number of the grammar). ``ONSET`` is a time with unit
``s``, ``min``, ``h`` or ``d`` (``stuck_on:7@50h``); without it the fault is
present from t = 0. A zone takes at most one fault of each device: one heater fault
(``failed``, ``stuck_on`` or ``stuck_off``: an element failed open and a relay stuck
closed or open cannot both describe its power), one thermocouple fault, one air gap
and one blanket thermocouple fault (:func:`parse_faults`). Faults of different devices
of a zone combine (a failed heater beside an open thermocouple). Input overrides act
on the plant's input only: the controller still sees its own command and is not told.
Sensor overrides act on what is read (the zone temperature the controller and the
deflection estimator get, or the blanket temperature the controller's cutout gets), not
on the plant (:mod:`turbineshell.core.sensors`).
"""

from __future__ import annotations

import math
import re
import textwrap
from dataclasses import replace

from .kinds import FAULT_KINDS, N_ZONES, Fault, FaultKind

#: Longest excerpt of a user's text that an error message repeats [characters].
EXCERPT_CHARS = 60
_TIME_UNITS = {"s": 1.0, "min": 60.0, "h": 3600.0, "d": 86400.0}


class FaultSpecError(ValueError):
    """A fault specification that does not parse; the message lists the valid forms."""


def make_fault(kind: str, zones: tuple[int, ...] = (), factor: float | None = None,
               onset_s: float = 0.0) -> Fault:
    """A :class:`Fault` built from its parts, with its spec written by :func:`format_fault`.

    Parameters
    ----------
    kind : str
        A key of :data:`FAULT_KINDS`.
    zones : tuple of int, default ()
        1-based zones.
    factor : float, optional
        The kind's factor (default: the kind's default, if it takes one).
    onset_s : float, default 0
        When the fault starts [s].
    """
    k = FAULT_KINDS[kind]
    factor = k.default_factor if factor is None and k.factor_range is not None else factor
    fault = Fault(spec="", kind=kind, zones=tuple(zones), factor=factor, onset_s=onset_s)
    return replace(fault, spec=format_fault(fault))


def format_fault(fault: Fault) -> str:
    """The grammar's text of ``fault`` (the inverse of :func:`parse_fault`): the factor is
    always written for kinds that take one, the onset when it is not 0.

    Parameters
    ----------
    fault : Fault
    """
    kind = FAULT_KINDS[fault.kind]
    parts = [",".join(map(str, fault.zones))] if kind.takes_zones else []
    if kind.factor_range is not None:
        parts.append(f"{fault.factor:g}")
    onset = "" if fault.onset_s == 0 else f"@{fault.onset_s:g}s"
    return f"{fault.kind}:{':'.join(parts)}{onset}"


def grammar_help() -> str:
    """The fault grammar as shown by ``run.py --help`` and in error messages."""
    lines = ["fault specification: KIND:ARGS[@ONSET], valid forms:"]
    for kind in FAULT_KINDS.values():
        lines.append(f"  {kind.usage + '[@ONSET]':28s} {kind.help}")
    lines += [
        "  Z: zone 1..20 (1-10 upper half from the turbine end, 11-20 lower; 17 under 7),",
        "     or a comma list such as 15,16; a zone takes at most one heater fault",
        "     (failed, stuck_on, stuck_off), one thermocouple fault, one air gap and",
        "     one blanket thermocouple fault",
        "  ONSET: time with unit s, min, h or d, e.g. @50h (default: from t = 0)",
        *textwrap.wrap("allowed values: " + ", ".join(
            f"{k.name} {k.range_text()}" for k in FAULT_KINDS.values() if k.factor_range),
            width=86, initial_indent="  ", subsequent_indent="     "),
        "  KELVIN, K_PER_H: signed numbers, e.g. tc_bias:7:-5 reads 5 K low",
        "  zones, values and onsets are written in ASCII digits",
        "  examples: stuck_on:7   failed:15,16   airgap:3:20@24h   loss_lower:6",
        "            tc_open:7@50h   tc_drift:5:0.5@10h   btc_bias:12:-30@5h",
    ]
    return "\n".join(lines)


def excerpt(text: str, limit: int = EXCERPT_CHARS) -> str:
    """``repr(text)``, or for a text longer than ``limit`` characters the repr of its
    beginning, an ellipsis and its length: what an error message may repeat of what a
    user typed.

    Parameters
    ----------
    text : str
        The user's text.
    limit : int
        Longest text repeated whole [characters].

    Returns
    -------
    str
        ``'stuck_on:7'`` or ``'failed:7777777...'... (100004 characters)``.
    """
    text = str(text)
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit - 3]!r}... ({len(text)} characters)"


def _bare(text: str) -> str:
    """``text`` as a message shows a number or zone: whole if short, else an excerpt."""
    text = str(text)
    return text if len(text) <= EXCERPT_CHARS else excerpt(text)


def _fail(spec: str, why: str):
    raise FaultSpecError(f"invalid fault {excerpt(spec)}: {why}\n{grammar_help()}")


#: A number of the grammar: ASCII digits only (``float`` and ``int`` also take other
#: scripts' digits and ``_`` separators, which would reach folder names), and the words
#: inf and nan, so that the message can say why they are refused.
_NUMBER = re.compile(r"\s*[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
                     r"|(?i:inf|infinity|nan))\s*", re.ASCII)
_ZONE = re.compile(r"\s*[0-9]+\s*", re.ASCII)


def parse_time(text: str, spec: str = "") -> float:
    """``'50h'`` -> 180000.0 [s]; the unit is required.

    Parameters
    ----------
    text : str
        A number and a unit: s, min, h or d.
    spec : str, default ""
        The fault spec it came from, named in the error.
    """
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-z]+)\s*", text, re.ASCII)
    if not m or m.group(2) not in _TIME_UNITS:
        _fail(spec or text,
              f"onset {excerpt(text)} is not a time with unit s, min, h or d (e.g. 50h)")
    value = float(m.group(1)) * _TIME_UNITS[m.group(2)]
    if not math.isfinite(value):
        _fail(spec or text, f"onset {excerpt(text)} is not finite")
    return value


def _parse_zones(text: str, spec: str) -> tuple[int, ...]:
    zones = []
    for part in text.split(","):
        if not _ZONE.fullmatch(part):
            _fail(spec, f"zone {excerpt(part.strip())} is not an integer 1..{N_ZONES} "
                        "(ASCII digits)")
        digits = part.strip().lstrip("0") or "0"
        if len(digits) > len(str(N_ZONES)):  # int() refuses over 4300 digits: never call it
            _fail(spec, f"zone {_bare(part.strip())} is outside 1..{N_ZONES}")
        z = int(digits)
        if not 1 <= z <= N_ZONES:
            _fail(spec, f"zone {z} is outside 1..{N_ZONES}")
        if z in zones:
            _fail(spec, f"zone {z} is listed twice")
        zones.append(z)
    return tuple(zones)


def _parse_factor(text: str, kind: FaultKind, spec: str) -> float:
    if not _NUMBER.fullmatch(text):
        _fail(spec, f"factor {excerpt(text)} is not a number (ASCII digits, e.g. 6 or 0.5)")
    value = float(text)
    lo, hi = kind.factor_range
    low_ok = value > lo if kind.factor_above_lower else value >= lo
    if not (math.isfinite(value) and low_ok and value <= hi):
        _fail(spec, f"factor {_bare(text.strip())} is outside the allowed range "
                    f"{kind.range_text()}")
    return value


def parse_fault(spec: str) -> Fault:
    """Parse one ``KIND:ARGS[@ONSET]`` specification (see the module docstring).

    Parameters
    ----------
    spec : str
        The specification, e.g. ``"stuck_on:7@50h"``.

    Returns
    -------
    Fault
        The parsed fault.

    Raises
    ------
    FaultSpecError
        Naming the bad part (an excerpt of at most :data:`EXCERPT_CHARS` characters of
        the specification) and listing the valid forms.
    """
    text = spec.strip()
    body, at, onset_text = text.partition("@")
    if at and not onset_text.strip():
        _fail(spec, "the onset after '@' is empty (e.g. @50h)")
    onset = parse_time(onset_text, spec) if at else 0.0
    kind_name, sep, args = body.partition(":")
    kind = FAULT_KINDS.get(kind_name.strip())
    if kind is None:
        _fail(spec, f"unknown kind {excerpt(kind_name.strip())}: valid kinds are "
                    f"{', '.join(FAULT_KINDS)}")
    if not sep or not args.strip():
        _fail(spec, f"{kind.name} needs arguments: {kind.usage}")
    parts = args.split(":")
    zones, factor = (), kind.default_factor
    if kind.takes_zones:
        zones = _parse_zones(parts[0], spec)
        rest = parts[1:]
        if rest and kind.factor_range is None:
            _fail(spec, f"{kind.name} takes no factor: {kind.usage}")
        if len(rest) > 1:
            _fail(spec, f"too many ':' fields: {kind.usage}")
        if rest:
            factor = _parse_factor(rest[0], kind, spec)
        elif kind.factor_range is not None and kind.default_factor is None:
            _fail(spec, f"{kind.name} needs its value: {kind.usage}")
    else:
        if len(parts) != 1:
            _fail(spec, f"too many ':' fields: {kind.usage}")
        factor = _parse_factor(parts[0], kind, spec)
    return Fault(spec=text, kind=kind.name, zones=zones, factor=factor, onset_s=onset)


def parse_faults(specs) -> list[Fault]:
    """Parse several specifications and reject contradictory combinations.

    Two faults contradict each other when they set the same FMU variable (``failed:7``
    and ``failed:7@10h``; ``tc_open:7`` and ``tc_bias:7:5``) or describe the same device
    of one zone twice, whatever their onsets: a heater is failed open, or its relay is
    stuck closed, or stuck open (``failed:7`` with ``stuck_on:7`` would be no power and
    full power at once; ``failed:7`` with ``stuck_off:7`` two causes of one effect, the
    second never seen). Faults of different devices of a zone combine.

    Parameters
    ----------
    specs : iterable of str
        The specifications.

    Returns
    -------
    list of Fault
        In the given order.

    Raises
    ------
    FaultSpecError
        For a specification that does not parse, or naming both specifications of a
        contradictory pair.
    """
    faults = [parse_fault(s) for s in specs]
    targets: dict[str, str] = {}
    devices: dict[tuple[str, int], str] = {}
    for fault in faults:
        for override in fault.overrides():
            other = targets.get(override.variable)
            if other is not None:
                raise FaultSpecError(
                    f"faults {excerpt(other)} and {excerpt(fault.spec)} both set "
                    f"{override.variable}: give each zone and factor at most one fault"
                )
            targets[override.variable] = fault.spec
        device = FAULT_KINDS[fault.kind].device
        for zone in fault.zones if device else ():
            other = devices.get((device, zone))
            if other is not None:
                kinds = ", ".join(k.name for k in FAULT_KINDS.values() if k.device == device)
                raise FaultSpecError(
                    f"faults {excerpt(other)} and {excerpt(fault.spec)} both describe the "
                    f"{device} of zone {zone}: a zone takes at most one {device} fault "
                    f"({kinds})"
                )
            devices[(device, zone)] = fault.spec
    return faults


