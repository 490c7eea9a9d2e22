"""The FMUs' interface: one declaration of each FMU's ports and of the closed loop's wiring.

Every FMU variable name outside the core dataclasses' parameters is declared here,
once: the slaves register their variables from these groups (:func:`register`), and
the fmpy master, the OSP-IS configuration, the SSD, the wiring table of
``docs/fmus.md``, the results files' columns and the fault injection take their
names from them (``tests/test_ports.py`` checks that no other module spells them).

Shape of the declaration:

* :class:`PortGroup`: one family of variables, ``pattern`` (``"heater_cmd_{zone}"``,
  ``"T_upper_{node}"``, ``"K_{i}_{j}"`` or a plain name), ``index`` (the index set:
  ``zone`` 1..20, ``station`` 1..10, ``node`` 0..11, ``element`` 1..5 beam elements,
  ``station_pair`` (i, j) row-major, or None for one scalar), causality, variability,
  type, unit (written as the description's trailing ``[unit]``, which the FMU build
  turns into ``unit``/``displayUnit``: :attr:`PortGroup.display_unit`), range, start
  and a description template (``{zone}`` becomes :func:`zone_label`);
* :class:`FmuPorts`: one FMU's groups in registration order (value-reference order),
  by key: :data:`PLANT`, :data:`ESTIMATOR`, :data:`CONTROLLER` (:data:`ELEMENTS` by
  system element name);
* :class:`Link`: one run of scalar connections output -> input of the closed loop,
  :data:`LINKS` (what the Gauss-Seidel master exchanges, what the OSP-IS configuration
  and the SSD connect); :func:`connections` expands them to one entry per scalar.

Numpy-only (with the core), bundled into every FMU: no fmpy, no pythonfmu import.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from turbineshell.core.controller import ControllerParameters
from turbineshell.core.deflection import BeamGeometry
from turbineshell.core.parameters import PlantConditions, station_of

N_PER_HALF = 10
N_ZONES = 2 * N_PER_HALF
ZONES = range(1, N_ZONES + 1)
STATIONS = range(1, N_PER_HALF + 1)
NODES = range(N_PER_HALF + 2)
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

#: Index sets of :attr:`PortGroup.index`.
INDEX_SETS: dict[str | None, tuple] = {
    "zone": tuple(ZONES),
    "station": tuple(STATIONS),
    "node": tuple(NODES),
    "element": tuple(ELEMENTS_OF_BEAM),
    "station_pair": tuple((i, j) for i in STATIONS for j in STATIONS),
    None: (None,),
}
#: Display unit the FMU build gives a unit (the first of ``turbineshell.fmu.build.KNOWN_UNITS``;
#: a ``"K, difference"`` gets ``relativeQuantity`` instead).
DISPLAY_UNITS = {"K": "degC", "m": "mm", "K/m": "K/mm"}
#: Units that mean dimensionless (no ``unit`` attribute).
DIMENSIONLESS = ("-", "1", "")


def zone_label(z: int) -> str:
    """``'zone 17 (lower half, station 7 from the turbine end)'``."""
    half, station = station_of(z, N_PER_HALF)
    return f"zone {z} ({half} half, station {station} from the turbine end)"


@dataclass(frozen=True)
class PortGroup:
    """One family of FMU variables (see the module docstring)."""

    key: str
    pattern: str
    index: str | None
    causality: str  # "input", "output" or "parameter"
    variability: str  # "continuous", "discrete", "tunable" or "fixed"
    type: str  # "Real", "Integer" or "Boolean"
    unit: str  # as in the description's trailing brackets; "-" = dimensionless
    description: str  # template: {zone} (a zone_label), {node}, {station}, {element}, {i}, {j}
    start: float | bool = 0.0
    range: tuple[float, float] | None = None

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
        """The ``unit`` attribute of the built FMU's variables (None: dimensionless)."""
        unit = self.unit.partition(",")[0].strip()
        return None if unit in DIMENSIONLESS else unit

    @property
    def display_unit(self) -> str | None:
        """The ``displayUnit`` the built FMU gives the variables (None: none)."""
        if self.si_unit is None or "," in self.unit:
            return None
        return DISPLAY_UNITS.get(self.si_unit)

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
        """The model-description text of index ``i``, ending with ``[unit]``."""
        fields = self._fields(i)
        if self.index == "zone":
            fields["zone"] = zone_label(i)
        return f"{self.description.format(**fields)} [{self.unit}]"

    def descriptions(self) -> list[str]:
        """:meth:`describe` of every index, in order."""
        return [self.describe(i) for i in self.indices]

    @property
    def family(self) -> str:
        """``heater_cmd_Z``-style text of the family (docs), or the scalar's name."""
        letters = {"zone": "Z", "station": "j", "node": "j", "element": "e",
                   "station_pair": "i_j", None: ""}
        if self.index is None:
            return self.pattern
        return self.pattern.split("{", 1)[0] + letters[self.index]


class FmuPorts:
    """One FMU's declared groups in registration order, by key."""

    def __init__(self, model: str, groups: Iterable[PortGroup]):
        self.model = model
        self.groups = tuple(groups)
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

    def lookup(self, name: str) -> PortGroup | None:
        """The group that declares variable ``name`` (None: not declared here)."""
        for g in self.groups:
            if name in g.names():
                return g
        return None


def _g(key, pattern, index, causality, variability, type_, unit, description, start=None,
       range_=None) -> PortGroup:
    if start is None:
        start = False if type_ == "Boolean" else 0.0
    return PortGroup(key, pattern, index, causality, variability, type_, unit, description,
                     start, range_)


def _inputs(type_, *rows):
    var = "continuous" if type_ == "Real" else "discrete"
    return [_g(r[0], r[1], r[2], "input", var, type_, *r[3:]) for r in rows]


def _outputs(type_, *rows):
    var = "continuous" if type_ == "Real" else "discrete"
    return [_g(r[0], r[1], r[2], "output", var, type_, *r[3:]) for r in rows]


def _tunable(type_, *rows):
    return [_g(r[0], r[1], r[2], "parameter", "tunable", type_, *r[3:]) for r in rows]


_CONTACT, _FACTOR = PlantConditions.CONTACT_RANGE, PlantConditions.FACTOR_RANGE
_THRESHOLD = ControllerParameters.THRESHOLD_RANGE_K
_OFF_K = ControllerParameters.THRESHOLD_OFF_K
_ENDS = "(0 and 11: unheated end half-cells)"

#: The plant FMU (fmus/plant): heater inputs, temperature and energy outputs, and the
#: fault and variability parameters (tunable), before the core dataclasses' parameters.
PLANT = FmuPorts("TurbineShellPlant", [
    *_inputs(
        "Boolean",
        ("heater_cmd", "heater_cmd_{zone}", "zone", "-",
         "Heater relay command of {zone}, true = on"),
        ("isolate", "isolate_{zone}", "zone", "-",
         "Isolation contactor of {zone} commanded open, true = heater de-energised whatever "
         "its relay (acts only with isolation_contactors)"),
    ),
    # outputs copied straight from the state vector first and contiguous (T_zone .. E_loss)
    *_outputs(
        "Real",
        ("T_zone", "T_zone_{zone}", "zone", "K",
         "Thermocouple (shell element) temperature of {zone}"),
        ("T_blanket", "T_blanket_{zone}", "zone", "K", "Blanket temperature of {zone}"),
        ("T_upper", "T_upper_{node}", "node", "K", "Upper shell node {node} temperature " + _ENDS),
        ("T_lower", "T_lower_{node}", "node", "K", "Lower shell node {node} temperature " + _ENDS),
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
])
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
])

#: The controller FMU (fmus/controller): its inputs and outputs, then the indexed tunable
#: parameters (registered between the core dataclass's, see the slave).
CONTROLLER = FmuPorts("CascadedShellController", [
    *_inputs(
        "Real",
        ("T_zone", "T_zone_{zone}", "zone", "K", "Measured temperature of {zone}", 600.0,
         T_RANGE_K),
        ("y_est", "y_est_{station}", "station", "m",
         "Estimated deflection at zone station {station}, positive upward", 0.0, (-0.1, 0.1)),
        ("P_heater", "P_heater_{zone}", "zone", "W", "Heater power feedback of {zone}", 0.0,
         (0.0, 1e7)),
        ("T_blanket", "T_blanket_{zone}", "zone", "K",
         "Blanket thermocouple of {zone}, for the over-temperature cutout", 600.0,
         T_BLANKET_RANGE_K),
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
                          "Latched: the power feedback of {zone} contradicted its command")),
    *_outputs("Integer", ("fault_kind", "fault_kind_{zone}", "zone", "-",
                          "Latched heater fault of {zone}: 0 none, 1 failed (on, no power), "
                          "2 relay stuck closed (off, power)")),
    *_outputs("Real", ("fault_time", "fault_time_{zone}", "zone", "s",
                       "Time the fault of {zone} was latched, -1 if none")),
    *_outputs("Integer", ("relay_operations", "relay_operations_{zone}", "zone", "-",
                          "Relay closings commanded for {zone} since t = 0")),
    *_outputs("Boolean", ("tc_fault", "tc_fault_{zone}", "zone", "-",
                          "Latched: the thermocouple of {zone} failed the observer's residual "
                          "test or left the plausible range")),
    *_outputs(
        "Real",
        ("tc_fault_time", "tc_fault_time_{zone}", "zone", "s",
         "Time the thermocouple fault of {zone} was latched, -1 if none"),
        ("T_used", "T_used_{zone}", "zone", "K",
         "Temperature of {zone} the relay and the outer loop used: the reading, or the "
         "observer's estimate while the thermocouple is suspect"),
    ),
    *_tunable(
        "Real",
        ("natural_profile", "natural_profile_K_{station}", "station", "K",
         "Natural axial shell temperature profile at station {station}", 600.0,
         (200.0, 1500.0)),
        ("y_desired", "y_desired_{station}", "station", "m",
         "Desired deflection at zone station {station}", 0.0, (-0.1, 0.1)),
        ("gain", "K_{i}_{j}", "station_pair", "K/m",
         "Outer-loop gain from the deflection error at station {j} to the references of "
         "station {i} (paper: 50 K/mm = 5e4 K/m on the diagonal)", 0.0, (-1e9, 1e9)),
        ("integral_gain", "Ki_{i}_{j}", "station_pair", "K/(m.s)",
         "Integral gain from the deflection error at station {j} to the integral of station "
         "{i} (0 everywhere: the paper's proportional loop)", 0.0, (-1e9, 1e9)),
        ("tc_threshold", "tc_threshold_{zone}", "zone", "K, difference",
         "Level threshold of the residual of the thermocouple of {zone}; 1000 never acts",
         _OFF_K, _THRESHOLD),
        ("tc_jump", "tc_jump_{zone}", "zone", "K, difference",
         "Jump threshold of the residual of the thermocouple of {zone} between two samples; "
         "1000 never acts", _OFF_K, _THRESHOLD),
    ),
])

#: The closed loop's system elements (the master's FMU instance names) and their ports.
ELEMENTS: dict[str, FmuPorts] = {"plant": PLANT, "estimator": ESTIMATOR,
                                 "controller": CONTROLLER}


@dataclass(frozen=True)
class Link:
    """Output ``start_group`` of element ``start`` at ``start_indices`` feeds input
    ``end_group`` of element ``end`` at ``end_indices`` (pairwise)."""

    start: str
    start_group: str
    start_indices: tuple
    end: str
    end_group: str
    end_indices: tuple
    note: str

    def source(self) -> PortGroup:
        """The output group the link starts from."""
        return ELEMENTS[self.start][self.start_group]

    def target(self) -> PortGroup:
        """The input group the link ends in."""
        return ELEMENTS[self.end][self.end_group]

    @property
    def type(self) -> str:
        """The FMI type of the link's variables (both ends have it)."""
        return self.source().type

    def pairs(self) -> list[tuple[str, str]]:
        """``(output name, input name)`` of every scalar connection, in order."""
        return list(zip(self.source().names(self.start_indices),
                        self.target().names(self.end_indices), strict=True))


def _link(start, start_group, end, end_group, note, start_indices=ZONES, end_indices=None):
    start_indices = tuple(start_indices)
    end_indices = start_indices if end_indices is None else tuple(end_indices)
    return Link(start, start_group, start_indices, end, end_group, end_indices, note)


_UPPER_ZONES, _LOWER_ZONES = ZONES[:N_PER_HALF], ZONES[N_PER_HALF:]

#: The closed loop (output -> input), in the order the OSP-IS configuration and the SSD
#: list it; the Gauss-Seidel master's exchange within a step is
#: plant -> estimator -> controller -> plant (``orchestration/cosim/master.py``).
LINKS: tuple[Link, ...] = (
    _link("plant", "T_zone", "estimator", "T_upper",
          "upper-half thermocouples (zones 1-10) -> estimator upper nodes 1-10",
          _UPPER_ZONES, STATIONS),
    _link("plant", "T_zone", "estimator", "T_lower",
          "lower-half thermocouples (zones 11-20) -> estimator lower nodes 1-10",
          _LOWER_ZONES, STATIONS),
    _link("estimator", "y_station", "controller", "y_est",
          "deflection estimate at the zone stations -> outer loop", STATIONS),
    _link("plant", "T_zone", "controller", "T_zone",
          "zone thermocouples -> relays, outer loop, thermocouple check"),
    _link("plant", "P_heater", "controller", "P_heater",
          "heater power feedback -> heater-fault detection (accommodation)"),
    _link("controller", "heater_cmd", "plant", "heater_cmd",
          "relay commands -> heaters"),
    _link("plant", "T_blanket", "controller", "T_blanket",
          "blanket thermocouples -> over-temperature cutout"),
    _link("controller", "isolate", "plant", "isolate",
          "isolation-contactor commands -> contactors (with the plant's isolation_contactors)"),
)


def connections() -> list[tuple[str, str, str, str, str]]:
    """``(start element, output, end element, input, type)`` of every scalar connection."""
    return [(link.start, a, link.end, b, link.type) for link in LINKS for a, b in link.pairs()]


def links(start: str, start_group: str, end: str) -> list[Link]:
    """The links from ``start_group`` of ``start`` into element ``end``, in order."""
    return [link for link in LINKS
            if (link.start, link.start_group, link.end) == (start, start_group, end)]


def readers(start: str, name: str) -> list[tuple[str, str]]:
    """``(element, input)`` of every input the output ``name`` of ``start`` feeds."""
    return [(end, b) for s, a, end, b, _ in connections() if (s, a) == (start, name)]


# ---------------------------------------------------------------------- registration
def register(slave, group: PortGroup):
    """Register ``group`` on a :class:`~turbineshell.fmu.glue.GuardedSlave` at consecutive
    value references; returns their slice (a scalar group: its value reference)."""
    add = getattr(slave, f"add_{group.causality}_{group.type.lower()}")
    args, kwargs = (group.start,), {}
    if group.causality != "output" and group.type != "Boolean":
        lo, hi = group.range if group.range is not None else (None, None)
        args += (lo, hi)
    if group.causality == "parameter":
        kwargs["tunable"] = group.variability == "tunable"
    vrs = slave.add_vector(add, group.names(), group.descriptions(), *args, **kwargs)
    return vrs.start if group.scalar else vrs


def register_all(slave, groups: Iterable[PortGroup]) -> dict:
    """:func:`register` each of ``groups`` in order; value references by group key."""
    return {g.key: register(slave, g) for g in groups}

