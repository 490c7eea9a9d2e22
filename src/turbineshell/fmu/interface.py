"""The FMUs' interface, declared: every variable of the three FMUs, once.

The declaration is written compactly as :class:`PortGroup` objects:

* :class:`PortGroup`: one family of variables, ``pattern`` (``"heater_cmd_{zone}"``,
  ``"T_upper_{node}"``, ``"K_{i}_{j}"`` or a plain name), ``index`` (the index set:
  ``zone`` 1..20, ``station`` 1..10, ``node`` 0..11, ``element`` 1..5 beam elements,
  ``station_pair`` (i, j) row-major, or None for one scalar), causality, variability,
  type, unit (written as the description's trailing ``[unit]``, which the FMU build
  turns into ``unit``/``displayUnit``: :attr:`PortGroup.display_unit`), range (the
  variables' min/max), start (one value, one per index, or a function giving them)
  and a description template (``{zone}`` becomes :func:`zone_label`); the float fields
  of the core's parameter dataclasses become one group each
  (:func:`turbineshell.fmu.dataclass_params.scalar_field_specs`);
* :class:`FmuPorts`: one FMU's groups in value-reference order and its model-level
  attributes, by key: :data:`PLANT`, :data:`ESTIMATOR`, :data:`CONTROLLER`
  (:data:`ELEMENTS` by system element name, :func:`element_of` for its other names);
* the index sets, the unit table (:data:`UNIT_DEFINITIONS`, which the FMU build writes
  too), the co-simulation capabilities and the accepted input ranges.

Built from it: each FMU's fmpy ``ModelDescription``, the lookups in it and the slaves'
registration (:mod:`turbineshell.fmu.descriptions`), and the closed loop's wiring
(:mod:`turbineshell.fmu.wiring`). The results files' columns are the declared names with
their unit (:meth:`PortGroup.column`); ``tests/test_ports.py`` checks that no other
module spells a declared name pattern.

Bundled into every FMU with the core; imports neither fmpy nor pythonfmu.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from turbineshell.core import DeflectionModel, HotShutdownProfile, ShellParameters, ThermalModel
from turbineshell.core.controller import MODE_FULL, ControllerParameters, controller_preset
from turbineshell.core.deflection import BeamGeometry
from turbineshell.core.parameters import PlantConditions, station_of
from turbineshell.core.units import COOLDOWN_S, ZERO_CELSIUS_K
from turbineshell.fmu.dataclass_params import scalar_field_specs

N_PER_HALF = 10
N_ZONES = 2 * N_PER_HALF
ZONES = range(1, N_ZONES + 1)
STATIONS = range(1, N_PER_HALF + 1)
NODES = range(N_PER_HALF + 2)
#: The unheated end cells, numbered as ``StateLayout.end_cells`` orders them: 1 upper
#: node 0, 2 upper node 11, 3 lower node 0, 4 lower node 11 (node 0 at the turbine end,
#: x = 0; node 11 at the generator end, x = L).
END_CELLS = range(1, 5)
ELEMENTS_OF_BEAM = range(1, BeamGeometry().n_elements + 1)
#: Accepted shell temperatures at FMU inputs [K]: outside is a sensor or wiring fault.
T_RANGE_K = (200.0, 1500.0)
#: Accepted blanket temperatures at the controller's cutout inputs [K]: wider, because a
#: blanket behind an air gap whose heater is never cut out (the paper's controller)
#: reaches about 2300 K in this model; outside is a sensor or wiring fault.
T_BLANKET_RANGE_K = (200.0, 4000.0)
#: Controller parameters registered tunable that may not change once a run has started
#: (the sample clock and the observer are set up at initialisation).
FIXED_DURING_RUN = ("sample_period_s", "observer_process_noise_K", "observer_sensor_noise_K",
                    "observer_disturbance_K")
#: Inputs an operator or the host sets, which no other FMU of the loop feeds (element,
#: group key): the explicit reset of the supervisor's safe mode.
OPERATOR_INPUTS = frozenset({("controller", "supervisor_reset")})
#: Controller parameters that are temperature differences (``[K, difference]``: no degC
#: offset in importers).
CONTROLLER_DIFFERENCES = frozenset({
    "hysteresis_K", "inner_offset_K", "observer_process_noise_K", "observer_sensor_noise_K",
    "observer_disturbance_K", "flatline_K", "blanket_check_K", "transmitter_noise_K",
    "transmitter_resolution_K"})

#: Index sets of :attr:`PortGroup.index`.
INDEX_SETS: dict[str | None, tuple] = {
    "zone": tuple(ZONES),
    "station": tuple(STATIONS),
    "node": tuple(NODES),
    "end": tuple(END_CELLS),
    "element": tuple(ELEMENTS_OF_BEAM),
    "station_pair": tuple((i, j) for i in STATIONS for j in STATIONS),
    None: (None,),
}
#: Unit definitions of the model descriptions: unit -> (SI base-unit exponents,
#: [(display unit, factor, offset)]); the FMU build writes the same table into the built
#: modelDescription.xml (``turbineshell.fmu.build`` imports it as ``KNOWN_UNITS``).
UNIT_DEFINITIONS: dict[str, tuple[dict[str, int], list[tuple[str, float, float]]]] = {
    "K": ({"K": 1}, [("degC", 1.0, -ZERO_CELSIUS_K)]),
    "m": ({"m": 1}, [("mm", 1000.0, 0.0)]),
    "W": ({"kg": 1, "m": 2, "s": -3}, []),
    "J": ({"kg": 1, "m": 2, "s": -2}, []),
    "s": ({"s": 1}, []),
    "W/K": ({"kg": 1, "m": 2, "s": -3, "K": -1}, []),
    "J/K": ({"kg": 1, "m": 2, "s": -2, "K": -1}, []),
    "mm": ({"m": 1}, []),
    "kg": ({"kg": 1}, []),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, []),
    "K/s": ({"K": 1, "s": -1}, []),
    "W/m2": ({"kg": 1, "s": -3}, []),
    "W/(m2.K)": ({"kg": 1, "s": -3, "K": -1}, []),
    "1/s": ({"s": -1}, []),
    "1/K": ({"K": -1}, []),
    "K/m": ({"m": -1, "K": 1}, [("K/mm", 0.001, 0.0)]),
    "K/(m.s)": ({"m": -1, "s": -1, "K": 1}, [("K/(mm.h)", 3.6, 0.0)]),
    "kg/m": ({"kg": 1, "m": -1}, []),
    "J/(kg.K)": ({"m": 2, "s": -2, "K": -1}, []),
    "W/(m.K)": ({"kg": 1, "m": 1, "s": -3, "K": -1}, []),
    "W.m/K": ({"kg": 1, "m": 3, "s": -3, "K": -1}, []),
}
#: Units every model description defines first, in this order (then the others it uses,
#: sorted), as the FMU build writes them (``turbineshell.fmu.build`` imports these).
STANDARD_UNITS = ("K", "m", "W", "J", "s", "W/K")
#: Display unit of a unit (the first of :data:`UNIT_DEFINITIONS`; a ``"K, difference"``
#: gets ``relativeQuantity`` instead).
DISPLAY_UNITS = {unit: displays[0][0] for unit, (_, displays) in UNIT_DEFINITIONS.items()
                 if displays}
#: Units that mean dimensionless (no ``unit`` attribute).
DIMENSIONLESS = ("-", "1", "")
#: Order of the SI base units in a ``BaseUnit`` element.
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: What the model descriptions say generated them (the build's pythonfmu).
GENERATION_TOOL = "PythonFMU 0.7.0"
#: The co-simulation capabilities of every FMU (pythonfmu's, built with
#: ``--handle-state --serialize-state``: ``turbineshell.fmu.build.PYTHONFMU_OPTIONS``).
COSIMULATION_FLAGS = {
    "needsExecutionTool": True, "canHandleVariableCommunicationStepSize": True,
    "canInterpolateInputs": False, "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
    "canNotUseMemoryManagementFunctions": True,
}


def end_cell_label(e: int) -> str:
    """``'end cell 2 (upper half, node 11, the generator end x = L)'``."""
    half = "upper" if e <= 2 else "lower"
    node, end = ((0, "the turbine end x = 0") if e % 2 else
                 (N_PER_HALF + 1, "the generator end x = L"))
    return f"end cell {e} ({half} half, node {node}, {end})"


def zone_label(z: int) -> str:
    """``'zone 17 (lower half, station 7 from the turbine end)'``."""
    half, station = station_of(z, N_PER_HALF)
    return f"zone {z} ({half} half, station {station} from the turbine end)"


@functools.cache
def _hot_shutdown() -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    params = ShellParameters()
    model = ThermalModel(params)
    zone = model.zone_temperatures(model.initial_state())[:, 0]
    deflection = DeflectionModel(params)
    upper, lower = deflection.nodes_from_zones(zone, N_PER_HALF)
    estimate = deflection.deflection(upper, lower)[:N_PER_HALF]
    ends = model.initial_state()[model.layout.end_cells, 0]
    return tuple(zone.tolist()), tuple(estimate.tolist()), tuple(ends.tolist())


def hot_shutdown_inputs() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Zone temperatures [K] right after the nominal hot shutdown and their deflection
    estimate [m]: the start values of the controller's inputs, so a standalone run
    starts from a real state."""
    return _hot_shutdown()[:2]


def hot_shutdown_end_cells() -> tuple[float, ...]:
    """The end cells' temperatures [K] right after the nominal hot shutdown, in the order
    of :data:`END_CELLS`: the start values of the controller's end-cell inputs."""
    return _hot_shutdown()[2]


@dataclass(frozen=True)
class PortGroup:
    """One family of FMU variables (see the module docstring)."""

    key: str
    pattern: str
    index: str | None
    causality: str  # "input", "output" or "parameter"
    variability: str  # "continuous", "discrete", "tunable" or "fixed"
    type: str  # "Real", "Integer" or "Boolean"
    unit: str | None  # as in the description's trailing brackets; "-" = dimensionless,
    # None: the description has no brackets
    description: str  # template: {zone} (a zone_label), {node}, {station}, {element}, {i}, {j}
    #: One start value for every index, one per index (a tuple), or a function of no
    #: arguments giving either (evaluated when the model description is built).
    start: float | bool | tuple | Callable = 0.0
    range: tuple[float, float] | None = None
    #: ``(dataclass name, field name)`` of the core parameter field the group carries.
    field: tuple[str, str] | None = None

    @property
    def indices(self) -> tuple:
        """The group's indices (``(None,)`` for a scalar)."""
        return INDEX_SETS[self.index]

    @property
    def scalar(self) -> bool:
        """True for a group of one variable (no index)."""
        return self.index is None

    @property
    def si_unit(self) -> str | None:
        """The ``unit`` attribute of the variables (None: dimensionless or none)."""
        if self.unit is None:
            return None
        unit = self.unit.partition(",")[0].strip()
        return None if unit in DIMENSIONLESS else unit

    @property
    def display_unit(self) -> str | None:
        """The ``displayUnit`` of the variables (None: none)."""
        if self.si_unit is None or "," in self.unit:
            return None
        return DISPLAY_UNITS.get(self.si_unit)

    @property
    def relative_quantity(self) -> bool:
        """True for a temperature difference (``[K, difference]``)."""
        return self.unit is not None and self.unit.partition(",")[2].strip() == "difference"

    @property
    def initial(self) -> str:
        """The FMI 2.0 ``initial`` of the variables (the default of their causality)."""
        return "calculated" if self.causality == "output" else "exact"

    def starts(self) -> tuple:
        """The start value of every index, in order."""
        start = self.start() if callable(self.start) else self.start
        if isinstance(start, tuple | list):
            if len(start) != len(self.indices):
                raise ValueError(f"{self.key}: {len(start)} start values for "
                                 f"{len(self.indices)} variables")
            return tuple(start)
        return (start,) * len(self.indices)

    def _fields(self, i) -> dict:
        if self.index == "station_pair":
            return {"i": i[0], "j": i[1]}
        if self.index is None:
            return {}
        return {self.index: i}

    def name(self, i=None) -> str:
        """The variable of index ``i`` (a scalar group: its one name)."""
        return self.pattern.format(**self._fields(i))

    def names(self, indices: Iterable | None = None) -> list[str]:
        """The variables of ``indices`` (default all), in order."""
        return [self.name(i) for i in (self.indices if indices is None else indices)]

    def column(self, i=None) -> str:
        """The results files' column of index ``i``: the name, then ``_<unit>`` if it has
        one (``T_zone_7_K``, ``heater_cmd_7``)."""
        unit = self.si_unit
        return self.name(i) + (f"_{unit}" if unit else "")

    def describe(self, i=None) -> str:
        """The model-description text of index ``i``, ending with ``[unit]`` (if any)."""
        fields = self._fields(i)
        if self.index == "zone":
            fields["zone"] = zone_label(i)
        elif self.index == "end":
            fields["end"] = end_cell_label(i)
        text = self.description.format(**fields)
        return text if self.unit is None else f"{text} [{self.unit}]"

    def descriptions(self) -> list[str]:
        """:meth:`describe` of every index, in order."""
        return [self.describe(i) for i in self.indices]

    @property
    def family(self) -> str:
        """``heater_cmd_Z``-style text of the family (docs), or the scalar's name."""
        letters = {"zone": "Z", "station": "j", "node": "j", "end": "c", "element": "e",
                   "station_pair": "i_j", None: ""}
        if self.index is None:
            return self.pattern
        return self.pattern.split("{", 1)[0] + letters[self.index]


class FmuPorts:
    """One FMU's declared groups in value-reference order, by key, and its model-level
    attributes (what :func:`model_description` builds from)."""

    def __init__(self, model: str, groups: Iterable[PortGroup], *, description: str,
                 stop_time_s: float, step_size_s: float, author: str = "turbineshell",
                 version: str = "0.1.0"):
        self.model = model
        self.groups = tuple(groups)
        self.description, self.author, self.version = description, author, version
        self.stop_time_s, self.step_size_s = stop_time_s, step_size_s
        self._by_key = {g.key: g for g in self.groups}
        assert len(self._by_key) == len(self.groups), model

    def __getitem__(self, key: str) -> PortGroup:
        return self._by_key[key]

    def __contains__(self, key: str) -> bool:
        return key in self._by_key

    def __iter__(self):
        return iter(self.groups)

    def of(self, causality: str) -> tuple[PortGroup, ...]:
        """The groups of one causality (``"input"``, ``"output"``, ``"parameter"``)."""
        return tuple(g for g in self.groups if g.causality == causality)

    def fields(self, dataclass_name: str) -> dict[str, str]:
        """``{field name: group key}`` of the groups that carry the float fields of the
        core dataclass ``dataclass_name``, in order."""
        return {g.field[1]: g.key for g in self.groups
                if g.field is not None and g.field[0] == dataclass_name}

    def lookup(self, name: str) -> PortGroup | None:
        """The group that declares variable ``name`` (None: not declared here)."""
        for g in self.groups:
            if name in g.names():
                return g
        return None


def _g(key, pattern, index, causality, variability, type_, unit, description, start=None,
       range_=None, field=None) -> PortGroup:
    if start is None:
        start = False if type_ == "Boolean" else 0.0
    return PortGroup(key, pattern, index, causality, variability, type_, unit, description,
                     start, range_, field)


def _inputs(type_, *rows):
    var = "continuous" if type_ == "Real" else "discrete"
    return [_g(r[0], r[1], r[2], "input", var, type_, *r[3:]) for r in rows]


def _outputs(type_, *rows):
    var = "continuous" if type_ == "Real" else "discrete"
    return [_g(r[0], r[1], r[2], "output", var, type_, *r[3:]) for r in rows]


def _tunable(type_, *rows):
    return [_g(r[0], r[1], r[2], "parameter", "tunable", type_, *r[3:]) for r in rows]


def _fixed(type_, *rows):
    return [_g(r[0], r[1], r[2], "parameter", "fixed", type_, *r[3:]) for r in rows]


def _dataclass_fields(instance, variability, prefix="", differences=()) -> list[PortGroup]:
    """One Real parameter group per float field of a core dataclass instance (its value
    the start, its ``RANGES`` entry the range, its docstring line the description)."""
    return [_g(prefix + s.name, prefix + s.name, None, "parameter", variability, "Real",
               s.unit, s.description.replace("{", "{{").replace("}", "}}"), s.value,
               s.range, (type(instance).__name__, s.name))
            for s in scalar_field_specs(instance, differences)]


_CONTACT, _FACTOR = PlantConditions.CONTACT_RANGE, PlantConditions.FACTOR_RANGE
_THRESHOLD = ControllerParameters.THRESHOLD_RANGE_K
_OFF_K = ControllerParameters.THRESHOLD_OFF_K
_ENDS = "(0 and 11: unheated end half-cells)"
_SHELL = ShellParameters()
_NOMINAL = controller_preset()  # the controller FMU's defaults: the robust design

_ISOLATE = _inputs(
    "Boolean",
    ("isolate", "isolate_{zone}", "zone", "-",
     "Isolation contactor of {zone} commanded open, true = heater de-energised whatever "
     "its relay (acts only with isolation_contactors)"),
)[0]

#: The plant FMU (fmus/plant): heater inputs, temperature and energy outputs, the fault
#: and variability parameters (tunable), then the core dataclasses' parameters (fixed).
PLANT = FmuPorts("TurbineShellPlant", [
    *_inputs(
        "Boolean",
        ("heater_cmd", "heater_cmd_{zone}", "zone", "-",
         "Heater relay command of {zone}, true = on"),
    ),
    _ISOLATE,
    # outputs copied straight from the state vector first and contiguous (T_zone .. E_loss)
    *_outputs(
        "Real",
        ("T_zone", "T_zone_{zone}", "zone", "K",
         "Thermocouple (shell element) temperature of {zone}"),
        ("T_blanket", "T_blanket_{zone}", "zone", "K", "Blanket temperature of {zone}"),
        ("T_upper", "T_upper_{node}", "node", "K", "Upper shell node {node} temperature " + _ENDS),
        ("T_lower", "T_lower_{node}", "node", "K", "Lower shell node {node} temperature " + _ENDS),
        ("T_end", "T_end_{end}", "end", "K",
         "End-cell thermocouple temperature of {end} (the hardware option "
         "end_cell_thermocouples; the same as its T_upper or T_lower node)"),
        ("T_rotor", "T_rotor", None, "K", "Lumped rotor temperature"),
        ("E_heater", "E_heater", None, "J", "Heater energy delivered since t = 0"),
        ("E_loss", "E_loss", None, "J", "Heat lost to ambient since t = 0"),
        ("P_heater", "P_heater_{zone}", "zone", "W",
         "Heater power feedback of {zone} over the last step"),
        ("E_stored", "E_stored", None, "J",
         "Sensible heat of shell, blankets and rotor relative to 0 K"),
        ("blanket_max", "T_blanket_max", None, "K",
         "Highest blanket temperature reached since t = 0"),
    ),
    # the plant's conditions (PlantConditions): tunable, so a master applies faults mid-run
    *_tunable(
        "Boolean",
        ("heater_failed", "heater_failed_{zone}", "zone", "-",
         "Heater of {zone} failed open: no power whatever the command"),
        ("heater_stuck_on", "heater_stuck_on_{zone}", "zone", "-",
         "Relay of {zone} stuck closed: full power whatever the command"),
    ),
    *_tunable(
        "Real",
        ("contact_resistance_factor", "contact_resistance_factor_{zone}", "zone", "-",
         "Contact-resistance multiplier of {zone}, 20 = out-of-spec air gap", 1.0, _CONTACT),
        ("ambient_loss_factor", "ambient_loss_factor_{zone}", "zone", "-",
         "Multiplier of the blanket loss conductance of {zone}", 1.0, _FACTOR),
        ("loss_lower_factor", "loss_lower_factor", None, "-",
         "Multiplier of all heat losses of the lower half (paper: x6, x7)", 1.0, _FACTOR),
        ("loss_upper_factor", "loss_upper_factor", None, "-",
         "Multiplier of all heat losses of the upper half", 1.0, _FACTOR),
        ("rotor_htc_factor", "rotor_htc_factor", None, "-",
         "Multiplier of the shell-to-rotor conductances", 1.0, _FACTOR),
        ("interhalf_htc_factor", "interhalf_htc_factor", None, "-",
         "Multiplier of the upper-to-lower conductances", 1.0, _FACTOR),
        ("axial_conduction_factor", "axial_conduction_factor", None, "-",
         "Multiplier of the axial conduction of both halves", 1.0, _FACTOR),
    ),
    # nominal physics and initial state: fixed, validated by the core dataclasses
    *_dataclass_fields(_SHELL, "fixed"),
    *_fixed(
        "Boolean",
        ("isolation_contactors", "isolation_contactors", None, "-",
         "One isolation contactor in series with each zone's relay, opened by the "
         f"{_ISOLATE.family} inputs; false: the paper's hardware", _SHELL.isolation_contactors),
    ),
    *_fixed(
        "Real",
        ("lower_loss_profile", "lower_loss_profile_{station}", "station", "-",
         "Lower-half loss conductance at station {station} as a multiple of the upper one",
         tuple(_SHELL.lower_loss_profile), (0.0, 1e3)),
    ),
    *_dataclass_fields(HotShutdownProfile(), "fixed", prefix="initial_",
                       differences={"lower_excess_K"}),
], description=(
    "Steam-turbine HP-IP shell thermal plant (Geveci): two finite-difference shell halves "
    "with Neumann ends, 20 blankets with binary heaters and contact resistance, lumped rotor"),
    stop_time_s=COOLDOWN_S, step_size_s=60.0)
#: The plant's zone-indexed condition parameters (PlantConditions fields of the same names).
PLANT_ZONE_CONDITIONS = ("heater_failed", "heater_stuck_on", "contact_resistance_factor",
                         "ambient_loss_factor")

#: The deflection FMU (fmus/deflection), the controller's estimator in the closed loop.
ESTIMATOR = FmuPorts("ShellDeflectionEstimator", [
    *_inputs(
        "Real",
        ("T_upper", "T_upper_{node}", "node", "K",
         "Upper shell node {node} temperature (1-10 = zones 1-10; 0, 11 = end cells)",
         600.0, T_RANGE_K),
        ("T_lower", "T_lower_{node}", "node", "K",
         "Lower shell node {node} temperature (1-10 = zones 11-20; 0, 11 = end cells)",
         600.0, T_RANGE_K),
    ),
    *_outputs(
        "Real",
        ("y_station", "y_station_{station}", "station", "m",
         "Vertical deflection at zone station {station} (x = {station}/11 L), positive upward"),
        ("y_mid", "y_mid", None, "m", "Vertical deflection at mid-span, positive upward"),
        ("dT_element", "dT_element_{element}", "element", "K, difference",
         "Top-minus-bottom temperature differential of beam element {element}"),
    ),
    *_fixed(
        "Boolean",
        ("estimate_end_nodes", "estimate_end_nodes", None, None,
         "Ignore inputs T_*_0 and T_*_11 and estimate the end cells from zones 1, 10, 11, 20",
         True),
    ),
    *_fixed(
        "Real",
        ("span_m", "span_m", None, "m", "Bearing-to-bearing beam span L", _SHELL.span_m,
         (0.1, 100.0)),
        ("beam_depth_m", "beam_depth_m", None, "m", "Effective beam depth t_b (pi D / 4)",
         _SHELL.beam_depth_m, (0.01, 20.0)),
        ("thermal_expansion_per_K", "thermal_expansion_per_K", None, "1/K",
         "Linear thermal expansion coefficient gamma", _SHELL.thermal_expansion_per_K,
         (0.0, 1e-4)),
    ),
], description=(
    "Stringed-beam vertical deflection of a steam-turbine shell (Geveci, Roark thermal bow), "
    "5 elements, closed form; positive = upward (hogging) = upper half hotter"),
    stop_time_s=3600.0, step_size_s=60.0)

#: The controller FMU (fmus/controller): its inputs (starting from the nominal hot
#: shutdown) and outputs, then its parameters, tunable but for the thermocouple check's
#: switch and the rated heater power; the defaults are the robust design.
CONTROLLER = FmuPorts("CascadedShellController", [
    *_inputs(
        "Real",
        ("T_zone", "T_zone_{zone}", "zone", "K", "Measured temperature of {zone}",
         lambda: hot_shutdown_inputs()[0], T_RANGE_K),
        ("y_est", "y_est_{station}", "station", "m",
         "Estimated deflection at zone station {station}, positive upward",
         lambda: hot_shutdown_inputs()[1], (-0.1, 0.1)),
        ("P_heater", "P_heater_{zone}", "zone", "W", "Heater power feedback of {zone}", 0.0,
         (0.0, 1e7)),
        ("T_blanket", "T_blanket_{zone}", "zone", "K",
         "Blanket thermocouple of {zone}, for the over-temperature cutout",
         lambda: hot_shutdown_inputs()[0], T_BLANKET_RANGE_K),
        ("T_end", "T_end_{end}", "end", "K",
         "End-cell thermocouple of {end}, for the deflection estimate's end cells (read "
         "only with end_cell_thermocouples)", hot_shutdown_end_cells, T_RANGE_K),
        ("T_zone2", "T_zone2_{zone}", "zone", "K",
         "Second element of the duplex thermocouple of {zone} (T_zone its first; read only "
         "with duplex_thermocouples)", lambda: hot_shutdown_inputs()[0], T_RANGE_K),
    ),
    *_inputs(
        "Boolean",
        ("supervisor_reset", "supervisor_reset", None, "-",
         "The explicit reset of the supervisor's safe mode: true over a step clears it at "
         "the next sample (the heaters controlled again; the blankets' shares learnt "
         "anew)"),
    ),
    *_outputs(
        "Boolean",
        ("heater_cmd", "heater_cmd_{zone}", "zone", "-", "Relay command of {zone}, true = on"),
        ("isolate", "isolate_{zone}", "zone", "-",
         "Isolation contactor of {zone} commanded open (its relay is stuck closed)"),
    ),
    *_outputs("Real", ("T_ref", "T_ref_{zone}", "zone", "K",
                       "Temperature reference of {zone}")),
    *_outputs("Boolean", ("heater_fault", "heater_fault_{zone}", "zone", "-",
                          "Latched: the power feedback of {zone} contradicted its command, "
                          "or its blanket thermocouple is implausible (fault_kind)")),
    *_outputs("Integer", ("fault_kind", "fault_kind_{zone}", "zone", "-",
                          "Latched heater fault of {zone}: 0 none, 1 failed (on, no power), "
                          "2 relay stuck closed (off, power), 3 blanket thermocouple "
                          "implausible (the cutout fails safe: heater held off)")),
    *_outputs("Real", ("fault_time", "fault_time_{zone}", "zone", "s",
                       "Time the fault of {zone} was latched, -1 if none")),
    *_outputs("Integer", ("relay_operations", "relay_operations_{zone}", "zone", "-",
                          "Relay closings commanded for {zone} since t = 0")),
    *_outputs("Boolean", ("tc_fault", "tc_fault_{zone}", "zone", "-",
                          "Latched: the thermocouple of {zone} failed the observer's residual "
                          "test or left the plausible range")),
    *_outputs("Integer", ("tc_element_out", "tc_element_out_{zone}", "zone", "-",
                          "The element of the duplex thermocouple of {zone} the observer "
                          "told faulty and took out: 1 the first (T_zone), 2 the second "
                          "(T_zone2), 0 none (one element per zone: always 0)")),
    *_outputs(
        "Real",
        ("tc_fault_time", "tc_fault_time_{zone}", "zone", "s",
         "Time the thermocouple fault of {zone} was first latched, -1 if none (a duplex "
         "thermocouple's zone keeps it after the faulty element is out)"),
        ("T_used", "T_used_{zone}", "zone", "K",
         "Temperature of {zone} the relay and the outer loop used: the reading, or the "
         "observer's estimate while the thermocouple is suspect"),
    ),
    *_outputs("Boolean", ("safe_mode", "safe_mode", None, "-",
                          "Latched: the supervisor's safe mode (the blankets of "
                          "supervisor_zones zones stepped against their elements again "
                          "within the watch after the shares were learnt anew): every "
                          "heater off, until supervisor_reset")),
    *_outputs("Real", ("safe_time", "safe_time", None, "s",
                       "Time the safe mode last latched, -1 if never"),
              ("relearn_time", "relearn_time", None, "s",
               "Time the supervisor last released the relaxed-blanket flags of "
               "supervisor_zones zones or more whose blankets stepped against their "
               "elements at once, and had the shares learnt anew (a plant change, no "
               "sensor's fault), -1 if never")),
    # the tunable parameters, contiguous from mode to flatline_samples
    *_tunable("Integer", ("mode", "mode", None, "-",
                          "Controller mode: 0 off (heaters never on), 1 inner loop only, 2 full",
                          MODE_FULL, (0, 2))),
    *_dataclass_fields(_NOMINAL, "tunable", differences=CONTROLLER_DIFFERENCES),
    *_tunable(
        "Real",
        ("natural_profile", "natural_profile_K_{station}", "station", "K",
         "Natural axial shell temperature profile at station {station}",
         tuple(_NOMINAL.natural_profile_K), (200.0, 1500.0)),
        ("y_desired", "y_desired_{station}", "station", "m",
         "Desired deflection at zone station {station}", 0.0, (-0.1, 0.1)),
        ("gain", "K_{i}_{j}", "station_pair", "K/m",
         "Outer-loop gain from the deflection error at station {j} to the references of "
         "station {i} (paper: 50 K/mm = 5e4 K/m on the diagonal)",
         tuple(_NOMINAL.gain_K_per_m), (-1e9, 1e9)),
        ("integral_gain", "Ki_{i}_{j}", "station_pair", "K/(m.s)",
         "Integral gain from the deflection error at station {j} to the integral of station "
         "{i} (0 everywhere: the paper's proportional loop)",
         tuple(_NOMINAL.integral_gain_K_per_m_s), (-1e9, 1e9)),
    ),
    # tunable too, so that a scenario can select the paper's controller at t = 0
    *_tunable(
        "Boolean",
        ("accommodation", "accommodation", None, "-",
         "Latch heater faults from the power feedback and re-allocate (false: the paper)",
         _NOMINAL.accommodation),
        ("isolation", "isolation", None, "-",
         "Open a zone's isolation contactor when its relay is detected stuck closed (needs "
         "accommodation)", _NOMINAL.isolation),
        ("latency_compensation", "latency_compensation", None, "-",
         "Learn from the power feedback whether the commands reach the plant one step late "
         "(a Jacobi master) and count the pending pulse (false: the paper)",
         _NOMINAL.latency_compensation),
        ("end_cell_inference", "end_cell_inference", None, "-",
         "Take the end cells in the deflection estimate from the observer, whose end cells "
         "follow their neighbouring zones' learned disturbances (false: equal to their "
         "neighbours, the paper; acts with sensor_check)", _NOMINAL.end_cell_inference),
        ("end_cell_thermocouples", "end_cell_thermocouples", None, "-",
         "The end cells carry thermocouples (inputs T_end_1..4): the deflection estimate "
         "takes their readings for the end cells, before end_cell_inference (false: "
         "unmeasured, the paper's hardware)", _NOMINAL.end_cell_thermocouples),
        ("duplex_thermocouples", "duplex_thermocouples", None, "-",
         "Each zone carries a duplex thermocouple (inputs T_zone and T_zone2): the zone reads "
         "their mean while they agree, the observer arbitrates when they do not, and the "
         "element left reads alone (acts with sensor_check; false: one element, the "
         "paper's hardware)", _NOMINAL.duplex_thermocouples),
    ),
    *_tunable(
        "Real",
        ("tc_threshold", "tc_threshold_{zone}", "zone", "K, difference",
         "Level threshold of the residual of the thermocouple of {zone}; 1000 never acts",
         tuple(_NOMINAL.residual_threshold_K), _THRESHOLD),
        ("tc_jump", "tc_jump_{zone}", "zone", "K, difference",
         "Jump threshold of the residual of the thermocouple of {zone} between two samples; "
         "1000 never acts", tuple(_NOMINAL.jump_threshold_K), _THRESHOLD),
    ),
    *_tunable(
        "Integer",
        ("residual_persistence", "residual_persistence", None, "-",
         "Consecutive samples over its residual threshold that latch a thermocouple fault",
         _NOMINAL.residual_persistence, (1, 10_000)),
        ("allocation_min_zones_out", "allocation_min_zones_out", None, "-",
         "Zones out of the allocation (latched heater or thermocouple faults) at which the "
         "loop under lost authority takes over from the station-by-station loop",
         _NOMINAL.allocation_min_zones_out, (1, 2 * N_PER_HALF)),
        ("supervisor_zones", "supervisor_zones", None, "-",
         "Zones flagged by the relaxed-blanket test on steps of 5 x its threshold or more "
         "at which the supervisor releases the flags and has the shares learnt anew (again "
         "within the watch: the safe mode); 0: no supervisor (acts with sensor_check)",
         _NOMINAL.supervisor_zones, (0, 2 * N_PER_HALF)),
        ("flatline_samples", "flatline_samples", None, "-",
         "Samples running with a zone reading moved by at most flatline_K that latch a "
         "thermocouple fault (frozen)", _NOMINAL.flatline_samples, (1, 10_000_000)),
    ),
    # fixed: the observer is designed (and the check started) at initialisation
    *_fixed(
        "Boolean",
        ("sensor_check", "sensor_check", None, "-",
         "Check the zone thermocouples against the observer and use its estimate for the "
         "faulty ones (false: the paper)", _NOMINAL.sensor_check),
    ),
    *_fixed(
        "Real",
        ("heater_power_W", "heater_power_W", None, "W",
         "Rated heater power, for the feedback diagnostic", _SHELL.heater_power_W,
         (1.0, 1e7)),
    ),
], description=(
    "Cascaded shell-deflection controller (Geveci): relay per heating zone on references "
    "from the natural axial profile and a hold temperature, plus deflection feedback K e"),
    stop_time_s=COOLDOWN_S, step_size_s=60.0)

#: The closed loop's system elements (the master's FMU instance names) and their ports.
ELEMENTS: dict[str, FmuPorts] = {"plant": PLANT, "estimator": ESTIMATOR,
                                 "controller": CONTROLLER}
#: Other names of the elements (the FMU keys of ``orchestration.interop.fmus.FMU_SOURCES``).
ALIASES = {"deflection": "estimator"}


def element_of(name: str) -> str:
    """The element name of ``name``: an element name, an alias or an FMU's model name."""
    if name in ELEMENTS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    for element, ports in ELEMENTS.items():
        if name == ports.model:
            return element
    raise KeyError(f"no FMU {name!r}: valid names are {', '.join(ELEMENTS)} "
                   f"(or {', '.join(ALIASES)})")
