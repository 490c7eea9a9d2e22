"""The registry of fault kinds: what each kind is, how it acts on a plant's
:class:`~turbineshell.core.PlantConditions` (:meth:`FaultKind.apply`: a flag set, a factor
multiplied), the overrides that realise it (:meth:`FaultKind.overrides`: plant parameter,
input or sensor overrides carrying zone numbers; the FMU variable name is made only at the
FMU boundary, :attr:`ParameterOverride.variable`) and which heater fault the controller
should latch (:attr:`FaultKind.latch`). The grammar is :mod:`turbineshell.faults.grammar`,
what the engines consume :mod:`turbineshell.faults.schedule`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from turbineshell.core.controller import FAULT_BLANKET, FAULT_FAILED, FAULT_STUCK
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
from turbineshell.fmu.descriptions import name_of

N_ZONES = 20
AIRGAP_DEFAULT = 20.0
#: Allowed loss factors [-]: the plant's multiplier range, without its lower end (no heat
#: loss at all is no fault a plant can have).
FACTOR_RANGE = PlantConditions.FACTOR_RANGE
#: Allowed contact resistance factors of an air gap [-], the plant's.
CONTACT_RANGE = PlantConditions.CONTACT_RANGE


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
        return name_of("plant", self.field, self.zone)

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
        return name_of("plant", INPUT_FIELD, self.zone)


@dataclass(frozen=True)
class SensorOverride:
    """Change what the zone thermocouple of ``zone`` (or, ``blanket``, its blanket
    thermocouple) reads from ``onset_s`` on (its reading as the controller and the
    deflection estimator get it; the plant is not changed): ``mode`` is a
    :mod:`turbineshell.core.sensors` code (``TC_OPEN``, ``TC_STUCK``, ``TC_OFFSET`` with
    ``bias_K`` [K] and ``drift_K_per_s`` [K/s]).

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
    blanket : bool, default False
        The zone's blanket thermocouple, not its zone thermocouple.
    second : bool, default False
        The second element of the zone's duplex thermocouple (the zone thermocouple is
        its first).
    """

    zone: int
    mode: int
    bias_K: float = 0.0
    drift_K_per_s: float = 0.0
    onset_s: float = 0.0
    blanket: bool = False
    second: bool = False

    @property
    def variable(self) -> str:
        """The controller FMU input it overrides, ``T_zone_<zone>`` (the estimator's
        input of the same thermocouple gets the same reading), ``T_blanket_<zone>`` or
        ``T_zone2_<zone>``."""
        field = (BLANKET_SENSOR_FIELD if self.blanket
                 else SECOND_SENSOR_FIELD if self.second else SENSOR_FIELD)
        return name_of("controller", field, self.zone)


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
#: ... and a blanket thermocouple fault, and a fault of a duplex thermocouple's second
#: element.
BLANKET_SENSOR_FIELD = "T_blanket"
SECOND_SENSOR_FIELD = "T_zone2"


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
        ``"thermocouple"``; ``"blanket"``; ``"blanket thermocouple"``), of which a zone
        takes at most one fault; empty for half-wide kinds.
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
            offset = fault.factor if self.factor_range is not None else 0.0
            drifting = self.field.endswith("_drift")  # the factor: K/h, else a bias [K]
            bias, drift = (0.0, offset / 3600.0) if drifting else (offset, 0.0)
            return [SensorOverride(z, self.sensor_mode, bias, drift, fault.onset_s,
                                   self.device == BLANKET_TC_DEVICE,
                                   self.device == SECOND_TC_DEVICE)
                    for z in fault.zones]
        base = _nominal() if base is None else base
        if not self.takes_zones:
            return [ParameterOverride(self.field, None, self.value(base, fault), fault.onset_s)]
        return [ParameterOverride(self.field, z, self.value(base, fault, z), fault.onset_s)
                for z in fault.zones]


#: The device of the blanket thermocouple kinds, and of the second element's kinds.
BLANKET_TC_DEVICE = "blanket thermocouple"
SECOND_TC_DEVICE = "second thermocouple element"


def _second_element(kind: FaultKind) -> FaultKind:
    """The ``tc2_*`` kind of a zone thermocouple kind: the same fault of the second
    element of the zone's duplex thermocouple (``duplex_thermocouples``)."""
    rest = kind.name.removeprefix("tc_")
    return replace(kind, name=f"tc2_{rest}", usage=kind.usage.replace("tc_", "tc2_", 1),
                   help=kind.help.replace("thermocouple Z", "duplex thermocouple Z's second "
                                          "element", 1),
                   field=f"tc2_{rest}", device=SECOND_TC_DEVICE)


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
        FaultKind("btc_open", "btc_open:Z", "blanket thermocouple Z open circuit: reads "
                  f"up-scale ({kelvin_to_celsius(TC_OPEN_READING_K):g} degC)", True, None, None,
                  "btc_open", latch=FAULT_BLANKET, sensor_mode=TC_OPEN,
                  device=BLANKET_TC_DEVICE),
        FaultKind("btc_stuck", "btc_stuck:Z", "blanket thermocouple Z frozen at its reading "
                  "at the onset", True, None, None, "btc_stuck", latch=FAULT_BLANKET,
                  sensor_mode=TC_STUCK, device=BLANKET_TC_DEVICE),
        FaultKind("btc_bias", "btc_bias:Z:KELVIN", "blanket thermocouple Z reads KELVIN too "
                  "high (negative: too low)", True, None, BIAS_RANGE_K, "btc_bias",
                  latch=FAULT_BLANKET, sensor_mode=TC_OFFSET, device=BLANKET_TC_DEVICE),
    )
}
FAULT_KINDS |= {k.name: k for k in map(_second_element, [
    FAULT_KINDS[name] for name in ("tc_open", "tc_stuck", "tc_bias", "tc_drift")])}
#: The fault kinds that act on the thermocouples (what is read), not on the plant.
SENSOR_KINDS = tuple(k for k, v in FAULT_KINDS.items() if v.sensor_mode is not None)
