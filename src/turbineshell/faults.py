"""Fault specifications: grammar, registry of kinds, and their effects.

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

``Z`` is a zone 1..20 (1-10 upper half from the turbine end, 11-20 lower half,
17 under 7) or a comma list (``failed:15,16``), written in ASCII digits (as every
number of the grammar). ``ONSET`` is a time with unit
``s``, ``min``, ``h`` or ``d`` (``stuck_on:7@50h``); without it the fault is
present from t = 0. A zone takes at most one fault of each device: one heater fault
(``failed``, ``stuck_on`` or ``stuck_off``: an element failed open and a relay stuck
closed or open cannot both describe its power), one thermocouple fault and one air gap
(:func:`parse_faults`). Faults of different devices of a zone combine (a failed heater
beside an open thermocouple). Input overrides act on the plant's input only: the
controller still sees its own command and is not told. Sensor overrides act on
what is read (the zone temperature the controller and the deflection estimator
get), not on the plant (:mod:`turbineshell.core.sensors`).

This module is the project's one fault model. For each kind, :class:`FaultKind`
says how it parses, how it acts on a plant's :class:`~turbineshell.core.PlantConditions`
(:meth:`FaultKind.apply`: a flag set, a factor multiplied), how it is injected into
the FMUs (:meth:`FaultKind.overrides`: plant parameter or input overrides carrying zone
numbers; the FMU variable name is made only at the FMU boundary,
:attr:`ParameterOverride.variable`) and which heater fault the controller should latch
(:attr:`FaultKind.latch`). The campaign's rows enumerate faults of these kinds
(:data:`STUDY_KINDS`, used by :mod:`turbineshell.scenarios`).
"""

from __future__ import annotations

import math
import re
import textwrap
from dataclasses import dataclass, replace

import numpy as np

from turbineshell.core.controller import FAULT_FAILED, FAULT_STUCK
from turbineshell.core.parameters import PlantConditions
from turbineshell.core.sensors import (
    BIAS_RANGE_K,
    DRIFT_RANGE_K_PER_S,
    TC_OFFSET,
    TC_OPEN,
    TC_OPEN_READING_K,
    TC_STUCK,
)
from turbineshell.core.units import kelvin_to_celsius
from turbineshell.fmu.interface import CONTROLLER, PLANT, PLANT_ZONE_CONDITIONS

N_ZONES = 20
AIRGAP_DEFAULT = 20.0
#: Allowed loss factors [-]: the plant's multiplier range, without its lower end (no heat
#: loss at all is no fault a plant can have).
FACTOR_RANGE = PlantConditions.FACTOR_RANGE
#: Allowed contact resistance factors of an air gap [-], the plant's.
CONTACT_RANGE = PlantConditions.CONTACT_RANGE
#: Longest excerpt of a user's text that an error message repeats [characters].
EXCERPT_CHARS = 60
_TIME_UNITS = {"s": 1.0, "min": 60.0, "h": 3600.0, "d": 86400.0}


class FaultSpecError(ValueError):
    """A fault specification that does not parse; the message lists the valid forms."""


@dataclass(frozen=True)
class ParameterOverride:
    """Set a plant parameter at ``onset_s`` (and keep it).

    Parameters
    ----------
    field : str
        A :class:`~turbineshell.core.PlantConditions` field (the plant FMU's parameter
        family).
    zone : int or None
        Its 1-based zone, or None for a half-wide factor.
    value : float or bool
        The value the parameter is set to.
    onset_s : float, default 0
        When [s].
    """

    field: str
    zone: int | None
    value: float | bool
    onset_s: float = 0.0

    @property
    def variable(self) -> str:
        """The plant FMU parameter, e.g. ``heater_failed_7`` or ``loss_lower_factor``."""
        return PLANT[self.field].name(self.zone)

    def apply(self, conditions):
        """``conditions`` with this parameter set (what the FMU parameter means).

        Parameters
        ----------
        conditions : PlantConditions
        """
        if self.zone is None:
            return replace(conditions, **{self.field: self.value})
        return conditions.with_zone(self.field, self.zone, self.value)


@dataclass(frozen=True)
class InputOverride:
    """Force the plant's heater input of ``zone`` from ``onset_s`` on, whatever the
    controller commands (a relay stuck closed or open).

    Parameters
    ----------
    zone : int
        1-based zone.
    value : bool
        The value the input is forced to (True: stuck closed).
    onset_s : float, default 0
        From when [s].
    """

    zone: int
    value: bool
    onset_s: float = 0.0

    @property
    def variable(self) -> str:
        """The plant FMU input, ``heater_cmd_<zone>``."""
        return PLANT[INPUT_FIELD].name(self.zone)


@dataclass(frozen=True)
class SensorOverride:
    """Change what the zone thermocouple of ``zone`` reads from ``onset_s`` on (its
    reading as the controller and the deflection estimator get it; the plant is not
    changed): ``mode`` is a :mod:`turbineshell.core.sensors` code (``TC_OPEN``,
    ``TC_STUCK``, ``TC_OFFSET`` with ``bias_K`` [K] and ``drift_K_per_s`` [K/s]).

    Parameters
    ----------
    zone : int
        1-based zone.
    mode : int
        Thermocouple mode code.
    bias_K : float, default 0
        Offset of ``TC_OFFSET`` [K].
    drift_K_per_s : float, default 0
        Drift of ``TC_OFFSET`` [K/s].
    onset_s : float, default 0
        From when [s].
    """

    zone: int
    mode: int
    bias_K: float = 0.0
    drift_K_per_s: float = 0.0
    onset_s: float = 0.0

    @property
    def variable(self) -> str:
        """The controller FMU input it overrides, ``T_zone_<zone>`` (the estimator's
        input of the same thermocouple gets the same reading)."""
        return CONTROLLER[SENSOR_FIELD].name(self.zone)


@dataclass(frozen=True)
class Fault:
    """One parsed fault: its text, kind, zones, factor and onset.

    Parameters
    ----------
    spec : str
        Its text in the fault grammar (:func:`format_fault`).
    kind : str
        A key of :data:`FAULT_KINDS`.
    zones : tuple of int
        1-based zones (empty for half-wide kinds).
    factor : float or None
        The kind's factor, None for kinds without one.
    onset_s : float
        When the fault starts [s].
    """

    spec: str
    kind: str
    zones: tuple[int, ...]
    factor: float | None
    onset_s: float

    def overrides(self, base=None
                  ) -> list[ParameterOverride | InputOverride | SensorOverride]:
        """The plant parameter and input overrides that realise this fault (values from
        :meth:`apply` on ``base``, by default the nominal plant).

        Parameters
        ----------
        base : PlantConditions, optional
        """
        return FAULT_KINDS[self.kind].overrides(self, base)

    def apply(self, conditions):
        """``conditions`` with this fault's parameter effect (input kinds: unchanged).

        Parameters
        ----------
        conditions : PlantConditions
        """
        return FAULT_KINDS[self.kind].apply(conditions, self)

    @property
    def forced_inputs(self) -> dict[int, bool]:
        """Zone -> the value its heater input is forced to (input kinds only)."""
        forced = FAULT_KINDS[self.kind].forced_input
        return {} if forced is None else {z: forced for z in self.zones}


#: The plant input that input faults override (its group in turbineshell.fmu.interface).
INPUT_FIELD = "heater_cmd"
#: The controller input (and group) a thermocouple fault changes the reading of.
SENSOR_FIELD = "T_zone"


@dataclass(frozen=True)
class FaultKind:
    """A registered kind: how it parses, acts on the plant and is injected into the FMUs.

    Attributes
    ----------
    name : str
        The kind's name in the grammar, its key in :data:`FAULT_KINDS`.
    usage : str
        Its form in the grammar, e.g. ``stuck_on:Z[,Z...]``.
    help : str
        One line on what it does (:func:`grammar_help`).
    takes_zones : bool
        Whether it names zones (False: half-wide).
    default_factor : float or None
        The factor when the spec gives none; None for kinds without a factor.
    factor_range : tuple of float or None
        The allowed factor ``(lo, hi)`` (:meth:`range_text`); None: no factor.
    field : str
        The :class:`~turbineshell.core.PlantConditions` field it changes (a flag set for
        kinds without a factor, a factor multiplied otherwise), or ``heater_cmd`` for
        input kinds (the plant input it forces).
    forced_input : bool or None
        Input kinds: the value the plant input is forced to.
    latch : int
        The heater fault the controller should latch on the kind's zones
        (``controller.FAULT_FAILED`` / ``FAULT_STUCK``; 0 for none).
    sensor_mode : int or None
        Sensor kinds: the thermocouple mode (``core.sensors.TC_*``) of the kind's zones;
        the factor, if any, is the bias [K] or the drift [K/h].
    device : str
        The device of a zone the kind describes (``"heater"``: the element and its relay;
        ``"thermocouple"``; ``"blanket"``), of which a zone takes at most one fault;
        empty for half-wide kinds.
    factor_above_lower : bool
        The factor must be above the lower end of ``factor_range``, not equal to it (a
        loss factor of 0, no heat loss at all, is not a plant).
    """

    name: str
    usage: str
    help: str
    takes_zones: bool
    default_factor: float | None
    factor_range: tuple[float, float] | None
    field: str
    forced_input: bool | None = None
    latch: int = 0
    sensor_mode: int | None = None
    device: str = ""
    factor_above_lower: bool = False

    def range_text(self) -> str:
        """The allowed factor range, ``[lo, hi]`` or ``(lo, hi]``."""
        lo, hi = self.factor_range
        return f"{'(' if self.factor_above_lower else '['}{lo:g}, {hi:g}]"

    def value(self, conditions, fault: Fault, zone: int | None = None):
        """The value ``fault`` gives this kind's field in ``conditions`` (at ``zone``): the
        rule written once, for the plant conditions and for the FMU parameter.

        Parameters
        ----------
        conditions : PlantConditions
        fault : Fault
        zone : int, optional
            1-based zone; None for half-wide fields.
        """
        current = getattr(conditions, self.field)
        if zone is not None:
            current = current[zone - 1]
        return True if self.factor_range is None else current * fault.factor

    def apply(self, conditions, fault: Fault):
        """``conditions`` with ``fault`` (input and sensor kinds: unchanged).

        Parameters
        ----------
        conditions : PlantConditions
        fault : Fault
        """
        if self.forced_input is not None or self.sensor_mode is not None:
            return conditions
        if not self.takes_zones:
            return replace(conditions, **{self.field: self.value(conditions, fault)})
        values = list(getattr(conditions, self.field))
        for z in fault.zones:
            values[z - 1] = self.value(conditions, fault, z)
        return replace(conditions, **{self.field: tuple(values)})

    def overrides(self, fault: Fault, base=None):
        """The plant parameter or input overrides that realise ``fault`` (not validated
        here: the FMU checks every value it is given).

        Parameters
        ----------
        fault : Fault
        base : PlantConditions, optional
            The plant whose values the factors multiply (default: the nominal one).
        """
        if self.forced_input is not None:
            return [InputOverride(z, self.forced_input, fault.onset_s) for z in fault.zones]
        if self.sensor_mode is not None:
            bias = fault.factor if self.field == "tc_bias" else 0.0
            drift = fault.factor / 3600.0 if self.field == "tc_drift" else 0.0
            return [SensorOverride(z, self.sensor_mode, bias, drift, fault.onset_s)
                    for z in fault.zones]
        base = _nominal() if base is None else base
        if not self.takes_zones:
            return [ParameterOverride(self.field, None, self.value(base, fault), fault.onset_s)]
        return [ParameterOverride(self.field, z, self.value(base, fault, z), fault.onset_s)
                for z in fault.zones]


def _nominal():
    from turbineshell.core import PlantConditions

    return PlantConditions(n_zones=N_ZONES)


#: Registry of fault kinds (string-selected strategies, as scipy's METHODS).
FAULT_KINDS: dict[str, FaultKind] = {
    k.name: k
    for k in (
        FaultKind("failed", "failed:Z", "heater Z failed open: no power whatever the command",
                  True, None, None, "heater_failed", latch=FAULT_FAILED, device="heater"),
        FaultKind("stuck_on", "stuck_on:Z", "relay Z stuck closed: full power, controller "
                  "not told", True, None, None, INPUT_FIELD, forced_input=True,
                  latch=FAULT_STUCK, device="heater"),
        FaultKind("stuck_off", "stuck_off:Z", "relay Z stuck open: no power, controller "
                  "not told", True, None, None, INPUT_FIELD, forced_input=False,
                  latch=FAULT_FAILED, device="heater"),
        FaultKind("airgap", "airgap:Z[:FACTOR]", "out-of-spec air gap: contact resistance of "
                  f"blanket Z x FACTOR (default {AIRGAP_DEFAULT:g})", True, AIRGAP_DEFAULT,
                  CONTACT_RANGE, "contact_resistance_factor", device="blanket"),
        FaultKind("loss_lower", "loss_lower:FACTOR", "heat losses of the lower half x FACTOR "
                  "(paper: 6, 7)", False, None, FACTOR_RANGE, "loss_lower_factor",
                  factor_above_lower=True),
        FaultKind("loss_upper", "loss_upper:FACTOR", "heat losses of the upper half x FACTOR",
                  False, None, FACTOR_RANGE, "loss_upper_factor", factor_above_lower=True),
        FaultKind("tc_open", "tc_open:Z", "thermocouple Z open circuit: reads up-scale "
                  f"({kelvin_to_celsius(TC_OPEN_READING_K):g} degC)", True, None, None, "tc_open",
                  sensor_mode=TC_OPEN, device="thermocouple"),
        FaultKind("tc_stuck", "tc_stuck:Z", "thermocouple Z frozen at its reading at the onset",
                  True, None, None, "tc_stuck", sensor_mode=TC_STUCK, device="thermocouple"),
        FaultKind("tc_bias", "tc_bias:Z:KELVIN", "thermocouple Z reads KELVIN too high "
                  "(negative: too low)", True, None, BIAS_RANGE_K, "tc_bias",
                  sensor_mode=TC_OFFSET, device="thermocouple"),
        FaultKind("tc_drift", "tc_drift:Z:K_PER_H", "thermocouple Z error grows by K_PER_H "
                  "kelvin per hour from the onset", True, None,
                  tuple(3600.0 * v for v in DRIFT_RANGE_K_PER_S), "tc_drift",
                  sensor_mode=TC_OFFSET, device="thermocouple"),
    )
}
#: The fault kinds that act on the thermocouples (what is read), not on the plant.
SENSOR_KINDS = tuple(k for k, v in FAULT_KINDS.items() if v.sensor_mode is not None)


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


#: What a campaign row of each kind means, for a combination of zones ``combo`` and the
#: row's factor: the faults of one scenario. ``stuck_mixed`` is the other reading of the
#: paper's "two heaters stuck": the first zone's relay stuck closed, the second's open.
STUDY_KINDS = {
    "failed": lambda combo, factor, at: (make_fault("failed", combo, onset_s=at),),
    "stuck_on": lambda combo, factor, at: (make_fault("stuck_on", combo, onset_s=at),),
    "stuck_mixed": lambda combo, factor, at: (make_fault("stuck_on", combo[:1], onset_s=at),
                                              make_fault("stuck_off", combo[1:], onset_s=at)),
    "airgap": lambda combo, factor, at: (make_fault("airgap", combo, factor, at),),
    "loss_lower": lambda combo, factor, at: (make_fault("loss_lower", (), factor, at),),
    "loss_upper": lambda combo, factor, at: (make_fault("loss_upper", (), factor, at),),
    "nominal": lambda combo, factor, at: (),
    "tc_open": lambda combo, factor, at: (make_fault("tc_open", combo, onset_s=at),),
    "tc_stuck": lambda combo, factor, at: (make_fault("tc_stuck", combo, onset_s=at),),
    "tc_bias": lambda combo, factor, at: (make_fault("tc_bias", combo, factor, at),),
    "tc_drift": lambda combo, factor, at: (make_fault("tc_drift", combo, factor, at),),
}


def study_faults(kind: str, combo: tuple[int, ...], factor: float, onset_s: float = 0.0
                 ) -> tuple[Fault, ...]:
    """The faults of one campaign scenario: a row of ``kind`` at zones ``combo``, from
    ``onset_s`` [s].

    Parameters
    ----------
    kind : str
        A key of :data:`STUDY_KINDS`.
    combo : tuple of int
        1-based zones of the scenario.
    factor : float
        The row's factor (ignored by kinds without one).
    onset_s : float, default 0
        When the faults start [s].
    """
    return STUDY_KINDS[kind](tuple(combo), factor, onset_s)


def apply_faults(conditions, faults):
    """``conditions`` with every fault's parameter effect applied, in order.

    Parameters
    ----------
    conditions : PlantConditions
    faults : iterable of Fault
    """
    for fault in faults:
        conditions = fault.apply(conditions)
    return conditions


def forced_inputs(faults, n_zones: int = N_ZONES) -> np.ndarray:
    """The plant input override of faults present from t = 0, as the core's loop takes
    it: per zone -1 (the command passes), 0 (forced off) or 1 (forced on).

    Parameters
    ----------
    faults : iterable of Fault
    n_zones : int, default N_ZONES
        Zones of both halves.
    """
    override = np.full(n_zones, -1)
    for fault in faults:
        for zone, value in fault.forced_inputs.items():
            override[zone - 1] = int(value)
    return override


def expected_latches(faults, n_zones: int = N_ZONES) -> np.ndarray:
    """Per zone, the heater fault the controller should latch (``FaultKind.latch``).

    Parameters
    ----------
    faults : iterable of Fault
    n_zones : int, default N_ZONES
        Zones of both halves.
    """
    kinds = np.zeros(n_zones, np.int8)
    for fault in faults:
        latch = FAULT_KINDS[fault.kind].latch
        if latch:
            kinds[[z - 1 for z in fault.zones]] = latch
    return kinds


def grammar_help() -> str:
    """The fault grammar as shown by ``run.py --help`` and in error messages."""
    lines = ["fault specification: KIND:ARGS[@ONSET], valid forms:"]
    for kind in FAULT_KINDS.values():
        lines.append(f"  {kind.usage + '[@ONSET]':28s} {kind.help}")
    lines += [
        "  Z: zone 1..20 (1-10 upper half from the turbine end, 11-20 lower; 17 under 7),",
        "     or a comma list such as 15,16; a zone takes at most one heater fault",
        "     (failed, stuck_on, stuck_off), one thermocouple fault and one air gap",
        "  ONSET: time with unit s, min, h or d, e.g. @50h (default: from t = 0)",
        *textwrap.wrap("allowed values: " + ", ".join(
            f"{k.name} {k.range_text()}" for k in FAULT_KINDS.values() if k.factor_range),
            width=86, initial_indent="  ", subsequent_indent="     "),
        "  KELVIN, K_PER_H: signed numbers, e.g. tc_bias:7:-5 reads 5 K low",
        "  zones, values and onsets are written in ASCII digits",
        "  examples: stuck_on:7   failed:15,16   airgap:3:20@24h   loss_lower:6",
        "            tc_open:7@50h   tc_drift:5:0.5@10h",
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


def onset_step(onset_s: float, dt_s: float) -> int:
    """First communication step at or after ``onset_s`` [s] (the master and the
    in-process loop both start a fault there).

    Parameters
    ----------
    onset_s : float
        Onset [s].
    dt_s : float
        Communication step [s].
    """
    return int(math.ceil(onset_s / dt_s - 1e-9))


def to_core(faults, dt_s: float, n_zones: int = N_ZONES) -> dict:
    """The same faults as arguments of :func:`turbineshell.core.closed_loop.simulate`.

    Parameter overrides become ``PlantConditions`` (at t = 0) and
    ``ConditionsChange`` entries (at their onset step); input overrides become
    the ``input_override`` arrays. Used to check the co-simulation against the
    in-process loop and by batch studies.

    Parameters
    ----------
    faults : iterable of Fault
    dt_s : float
        Communication step [s]; onsets are rounded up to whole steps.
    n_zones : int, default N_ZONES
        Zones of both halves.
    """
    from turbineshell.core import PlantConditions
    from turbineshell.core.closed_loop import ConditionsChange

    override = [[-1] for _ in range(n_zones)]
    override_step = [[0] for _ in range(n_zones)]
    by_step: dict[int, list[ParameterOverride]] = {}
    sensors = []
    for fault in faults:
        for ov in fault.overrides():
            step = onset_step(ov.onset_s, dt_s)
            if isinstance(ov, InputOverride):
                override[ov.zone - 1] = [int(ov.value)]
                override_step[ov.zone - 1] = [step]
            elif isinstance(ov, SensorOverride):
                sensors.append(ov)
            else:
                by_step.setdefault(step, []).append(ov)
    conditions = PlantConditions(n_zones=n_zones)
    changes = []
    for step in sorted(by_step):
        for ov in by_step[step]:
            conditions = ov.apply(conditions)
        if step == 0:
            initial = conditions
        else:
            changes.append(ConditionsChange(step=step, conditions=(conditions,)))
    return {
        "conditions": initial if 0 in by_step else PlantConditions(n_zones=n_zones),
        "changes": tuple(changes),
        "input_override": override,
        "input_override_step": override_step,
        "sensor_faults": sensor_faults(sensors, dt_s, n_zones) if sensors else None,
    }


def sensor_faults(overrides, dt_s: float, n_zones: int = N_ZONES, runs: int = 1):
    """:class:`~turbineshell.core.sensors.SensorFaults` of one run (``runs`` copies)
    from :class:`SensorOverride` entries, their onsets in whole steps of ``dt_s``.

    Parameters
    ----------
    overrides : iterable of SensorOverride
    dt_s : float
        Communication step [s].
    n_zones : int, default N_ZONES
        Zones of both halves.
    runs : int, default 1
        Copies (columns).
    """
    from turbineshell.core.sensors import SensorFaults

    faults = SensorFaults.healthy(n_zones, 1)
    mode, step = faults.mode.copy(), faults.onset_step.copy()
    bias, drift = faults.bias_K.copy(), faults.drift_K_per_s.copy()
    for ov in overrides:
        i = ov.zone - 1
        mode[i], step[i] = ov.mode, onset_step(ov.onset_s, dt_s)
        bias[i], drift[i] = ov.bias_K, ov.drift_K_per_s
    return SensorFaults(*(np.repeat(a, runs, axis=1) for a in (mode, step, bias, drift)))


def plant_fmu_parameters(conditions) -> dict:
    """A core ``PlantConditions`` as plant-FMU parameter values (the inverse of to_core).

    Parameters
    ----------
    conditions : PlantConditions
    """
    params = {}
    for name in PLANT_ZONE_CONDITIONS:
        for zone, value in enumerate(getattr(conditions, name), start=1):
            params[PLANT[name].name(zone)] = value
    for name in conditions.scalar_factor_names():
        params[PLANT[name].name()] = getattr(conditions, name)
    return params
