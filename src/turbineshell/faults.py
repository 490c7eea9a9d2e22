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

``Z`` is a zone 1..20 (1-10 upper half from the turbine end, 11-20 lower half,
17 under 7) or a comma list (``failed:15,16``). ``ONSET`` is a time with unit
``s``, ``min``, ``h`` or ``d`` (``stuck_on:7@50h``); without it the fault is
present from t = 0. Input overrides act on the plant's input only: the
controller still sees its own command and is not told.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

N_ZONES = 20
AIRGAP_DEFAULT = 20.0
FACTOR_RANGE = (0.0, 1000.0)
CONTACT_RANGE = (1e-3, 1e4)
_TIME_UNITS = {"s": 1.0, "min": 60.0, "h": 3600.0, "d": 86400.0}


class FaultSpecError(ValueError):
    """A fault specification that does not parse; the message lists the valid forms."""


@dataclass(frozen=True)
class ParameterOverride:
    """Set a plant FMU parameter at ``onset_s`` (and keep it)."""

    name: str
    value: float | bool
    onset_s: float = 0.0


@dataclass(frozen=True)
class InputOverride:
    """Force a plant FMU input from ``onset_s`` on, whatever the controller commands."""

    name: str
    value: bool
    onset_s: float = 0.0


@dataclass(frozen=True)
class Fault:
    """One parsed fault: its text, kind, zones, factor and onset."""

    spec: str
    kind: str
    zones: tuple[int, ...]
    factor: float | None
    onset_s: float

    def overrides(self) -> list[ParameterOverride | InputOverride]:
        """The plant parameter and input overrides that realise this fault."""
        return FAULT_KINDS[self.kind].overrides(self)


@dataclass(frozen=True)
class FaultKind:
    """A registered kind: how its arguments parse and what it overrides."""

    name: str
    usage: str
    help: str
    takes_zones: bool
    default_factor: float | None
    factor_range: tuple[float, float] | None
    target: str  # FMU variable (with {z} for zone kinds)
    forced_input: bool | None = None  # input kinds: the value the plant input is forced to

    def overrides(self, fault: Fault):
        """The plant parameter or input overrides that realise ``fault``."""
        if self.forced_input is not None:
            return [InputOverride(self.target.format(z=z), self.forced_input, fault.onset_s)
                    for z in fault.zones]
        if self.takes_zones:
            value = True if self.factor_range is None else fault.factor
            return [ParameterOverride(self.target.format(z=z), value, fault.onset_s)
                    for z in fault.zones]
        return [ParameterOverride(self.target, fault.factor, fault.onset_s)]


#: Registry of fault kinds (string-selected strategies, as scipy's METHODS).
FAULT_KINDS: dict[str, FaultKind] = {
    k.name: k
    for k in (
        FaultKind("failed", "failed:Z", "heater Z failed open: no power whatever the command",
                  True, None, None, "heater_failed_{z}"),
        FaultKind("stuck_on", "stuck_on:Z", "relay Z stuck closed: full power, controller "
                  "not told", True, None, None, "heater_cmd_{z}", forced_input=True),
        FaultKind("stuck_off", "stuck_off:Z", "relay Z stuck open: no power, controller "
                  "not told", True, None, None, "heater_cmd_{z}", forced_input=False),
        FaultKind("airgap", "airgap:Z[:FACTOR]", "out-of-spec air gap: contact resistance of "
                  f"blanket Z x FACTOR (default {AIRGAP_DEFAULT:g})", True, AIRGAP_DEFAULT,
                  CONTACT_RANGE, "contact_resistance_factor_{z}"),
        FaultKind("loss_lower", "loss_lower:FACTOR", "heat losses of the lower half x FACTOR "
                  "(paper: 6, 7)", False, None, FACTOR_RANGE, "loss_lower_factor"),
        FaultKind("loss_upper", "loss_upper:FACTOR", "heat losses of the upper half x FACTOR",
                  False, None, FACTOR_RANGE, "loss_upper_factor"),
    )
}


def grammar_help() -> str:
    """The fault grammar as shown by ``run.py --help`` and in error messages."""
    lines = ["fault specification: KIND:ARGS[@ONSET], valid forms:"]
    for kind in FAULT_KINDS.values():
        lines.append(f"  {kind.usage + '[@ONSET]':28s} {kind.help}")
    lines += [
        "  Z: zone 1..20 (1-10 upper half from the turbine end, 11-20 lower; 17 under 7),",
        "     or a comma list such as 15,16",
        "  ONSET: time with unit s, min, h or d, e.g. @50h (default: from t = 0)",
        "  examples: stuck_on:7   failed:15,16   airgap:3:20@24h   loss_lower:6",
    ]
    return "\n".join(lines)


def _fail(spec: str, why: str):
    raise FaultSpecError(f"invalid fault {spec!r}: {why}\n{grammar_help()}")


def parse_time(text: str, spec: str = "") -> float:
    """``'50h'`` -> 180000.0 [s]; the unit is required."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-z]+)\s*", text)
    if not m or m.group(2) not in _TIME_UNITS:
        _fail(spec or text, f"onset {text!r} is not a time with unit s, min, h or d (e.g. 50h)")
    value = float(m.group(1)) * _TIME_UNITS[m.group(2)]
    if not math.isfinite(value):
        _fail(spec or text, f"onset {text!r} is not finite")
    return value


def _parse_zones(text: str, spec: str) -> tuple[int, ...]:
    zones = []
    for part in text.split(","):
        if not re.fullmatch(r"\s*\d+\s*", part):
            _fail(spec, f"zone {part.strip()!r} is not an integer 1..{N_ZONES}")
        z = int(part)
        if not 1 <= z <= N_ZONES:
            _fail(spec, f"zone {z} is outside 1..{N_ZONES}")
        if z in zones:
            _fail(spec, f"zone {z} is listed twice")
        zones.append(z)
    return tuple(zones)


def _parse_factor(text: str, kind: FaultKind, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        _fail(spec, f"factor {text!r} is not a number")
    lo, hi = kind.factor_range
    if not math.isfinite(value) or not lo <= value <= hi:
        _fail(spec, f"factor {text} is outside the allowed range [{lo:g}, {hi:g}]")
    return value


def parse_fault(spec: str) -> Fault:
    """Parse one ``KIND:ARGS[@ONSET]`` specification (see the module docstring)."""
    text = spec.strip()
    body, at, onset_text = text.partition("@")
    if at and not onset_text.strip():
        _fail(spec, "the onset after '@' is empty (e.g. @50h)")
    onset = parse_time(onset_text, spec) if at else 0.0
    kind_name, sep, args = body.partition(":")
    kind = FAULT_KINDS.get(kind_name.strip())
    if kind is None:
        _fail(spec, f"unknown kind {kind_name.strip()!r}: valid kinds are "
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
    else:
        if len(parts) != 1:
            _fail(spec, f"too many ':' fields: {kind.usage}")
        factor = _parse_factor(parts[0], kind, spec)
    return Fault(spec=text, kind=kind.name, zones=zones, factor=factor, onset_s=onset)


def parse_faults(specs) -> list[Fault]:
    """Parse several specifications and reject contradictory combinations."""
    faults = [parse_fault(s) for s in specs]
    targets: dict[str, str] = {}
    for fault in faults:
        for override in fault.overrides():
            other = targets.get(override.name)
            if other is not None:
                raise FaultSpecError(
                    f"faults {other!r} and {fault.spec!r} both set {override.name}: "
                    "give each zone and factor at most one fault"
                )
            targets[override.name] = fault.spec
    return faults


def to_core(faults, dt_s: float, n_zones: int = N_ZONES) -> dict:
    """The same faults as arguments of :func:`turbineshell.core.closed_loop.simulate`.

    Parameter overrides become ``PlantConditions`` (at t = 0) and
    ``ConditionsChange`` entries (at their onset step); input overrides become
    the ``input_override`` arrays. Used to check the co-simulation against the
    in-process loop and by batch studies.
    """
    from turbineshell.core import PlantConditions
    from turbineshell.core.closed_loop import ConditionsChange

    override = [[-1] for _ in range(n_zones)]
    override_step = [[0] for _ in range(n_zones)]
    by_step: dict[int, list[ParameterOverride]] = {}
    for fault in faults:
        for ov in fault.overrides():
            step = int(math.ceil(ov.onset_s / dt_s - 1e-9))
            if isinstance(ov, InputOverride):
                zone = int(ov.name.rsplit("_", 1)[1])
                override[zone - 1] = [int(ov.value)]
                override_step[zone - 1] = [step]
            else:
                by_step.setdefault(step, []).append(ov)
    conditions = PlantConditions(n_zones=n_zones)
    changes = []
    for step in sorted(by_step):
        for ov in by_step[step]:
            conditions = _apply_parameter(conditions, ov)
        if step == 0:
            initial = conditions
        else:
            changes.append(ConditionsChange(step=step, conditions=(conditions,)))
    return {
        "conditions": initial if 0 in by_step else PlantConditions(n_zones=n_zones),
        "changes": tuple(changes),
        "input_override": override,
        "input_override_step": override_step,
    }


def _apply_parameter(conditions, ov: ParameterOverride):
    from dataclasses import replace

    name, _, zone = ov.name.rpartition("_")
    if zone.isdigit():
        return conditions.with_zone(name, int(zone), ov.value)
    return replace(conditions, **{ov.name: ov.value})


def plant_fmu_parameters(conditions) -> dict:
    """A core ``PlantConditions`` as plant-FMU parameter values (the inverse of to_core)."""
    params = {}
    for name in ("heater_failed", "heater_stuck_on", "contact_resistance_factor",
                 "ambient_loss_factor"):
        for zone, value in enumerate(getattr(conditions, name), start=1):
            params[f"{name}_{zone}"] = value
    for name in conditions.scalar_factor_names():
        params[name] = getattr(conditions, name)
    return params
