"""The FMUs' fmpy model descriptions, built from the declaration, the lookups in them
and the slaves' registration.

:func:`model_description` (``"plant"``, ``"estimator"``, ``"controller"``) turns the
declaration (:mod:`turbineshell.fmu.interface`) into one
:class:`fmpy.model_description.ModelDescription` per FMU: every model variable with its
name, value reference, causality, variability, initial, type, start, unit, display unit,
min/max and description, the unit definitions, the default experiment, the
co-simulation capabilities and the model structure, as ``fmpy.read_model_description``
reads them from the built FMU's ``modelDescription.xml`` (``tests/test_ports.py``
compares the two). That object is what everything reads:

* the slaves register every variable from it (:func:`register_all`: one pythonfmu
  ``Real``/``Integer``/``Boolean`` per ``ModelVariable``, through the FMU glue, at the
  declared value reference), and take their model name, description, author, version
  and default experiment from it;
* the fmpy master (``orchestration/cosim/master.py``) builds its ports from
  :func:`variables` (and checks the loaded FMU has them at the same value references);
* the closed loop's wiring (:mod:`turbineshell.fmu.wiring`), the OSP-IS configuration,
  the SSD and the interface tables of the docs (``orchestration/interop/systems.py``,
  ``interface_tables.py``) resolve their variables in it;
* the fault variables and the study's parameter names are looked up in it
  (:func:`name_of`, :func:`variable`).

Bundled into every FMU with the declaration: it imports fmpy's ``model_description``
module (an installed package, like numpy) when it first builds a model description, and
pythonfmu's ``Fmi2Slave`` for its log categories then; the slaves' variables are
registered through the FMU glue.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

from turbineshell.fmu.interface import (
    COSIMULATION_FLAGS,
    ELEMENTS,
    GENERATION_TOOL,
    STANDARD_UNITS,
    UNIT_DEFINITIONS,
    element_of,
)

if TYPE_CHECKING:  # fmpy is imported when the first model description is built
    from fmpy.model_description import ModelDescription, ModelVariable

_PYTHON_TYPES = {"Real": float, "Integer": int, "Boolean": bool, "String": str}


def _text(type_: str, value) -> str:
    """A start, min or max value as an fmpy model description holds it: text, exact
    (Reals as ``repr``, so the value round-trips)."""
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Integer":
        if float(value) != int(value):
            raise ValueError(f"{value!r} is not an integer")
        return str(int(value))
    return repr(float(value))


def _bound(type_: str, value) -> str | None:
    if type_ not in ("Real", "Integer") or value is None or abs(float(value)) == float("inf"):
        return None
    return _text(type_, value)


class _Described:
    """One FMU's model description and its variables by group key and by name."""

    def __init__(self, element: str):
        from fmpy.model_description import (
            BaseUnit,
            Category,
            CoSimulation,
            DefaultExperiment,
            DisplayUnit,
            ModelDescription,
            ModelVariable,
            Unit,
            Unknown,
        )
        from pythonfmu import Fmi2Slave

        ports = ELEMENTS[element]
        md = ModelDescription(
            fmiVersion="2.0", modelName=ports.model, description=ports.description,
            author=ports.author, version=ports.version, generationTool=GENERATION_TOOL,
            variableNamingConvention="structured")
        md.coSimulation = CoSimulation(modelIdentifier=ports.model, **COSIMULATION_FLAGS)
        md.logCategories = [Category(name=n, description=d)
                            for n, d in Fmi2Slave.log_categories.items()]
        md.defaultExperiment = DefaultExperiment(startTime="0.0",
                                                 stopTime=str(float(ports.stop_time_s)),
                                                 stepSize=str(float(ports.step_size_s)))
        self.groups: dict[str, tuple[ModelVariable, ...]] = {}
        used: list[str] = []
        for g in ports:
            if g.type != "Real" and g.si_unit is not None:
                raise ValueError(f"{g.key}: only Real variables carry a unit")
            lo, hi = g.range if g.range is not None else (None, None)
            output = g.causality == "output"
            group = []
            for i, start in zip(g.indices, g.starts(), strict=True):
                v = ModelVariable(
                    name=g.name(i), valueReference=len(md.modelVariables), type=g.type,
                    python_type=_PYTHON_TYPES[g.type], description=g.describe(i),
                    causality=g.causality, variability=g.variability, initial=g.initial,
                    start=None if output else _text(g.type, start),
                    min=None if output else _bound(g.type, lo),
                    max=None if output else _bound(g.type, hi))
                if g.type == "Real":
                    v.unit, v.displayUnit = g.si_unit, g.display_unit
                    v.relativeQuantity = True if g.relative_quantity else None
                md.modelVariables.append(v)
                group.append(v)
            self.groups[g.key] = tuple(group)
            if g.type == "Real" and g.si_unit is not None:
                used.append(g.si_unit)
        for name in [*STANDARD_UNITS, *sorted(set(used) - set(STANDARD_UNITS))]:
            base, displays = UNIT_DEFINITIONS.get(name, ({}, []))
            md.unitDefinitions.append(Unit(
                name=name, baseUnit=BaseUnit(**base) if base else None,
                displayUnits=[DisplayUnit(name=d, factor=f, offset=o) for d, f, o in displays]))
        for index, v in enumerate(md.modelVariables, start=1):
            if v.causality == "output":
                md.outputs.append(Unknown(index=index, variable=v))
                if v.initial in ("approx", "calculated"):
                    md.initialUnknowns.append(Unknown(index=index, variable=v))
        self.md = md
        self.by_name = {v.name: v for v in md.modelVariables}
        assert len(self.by_name) == len(md.modelVariables), element


@functools.cache
def _described(element: str) -> _Described:
    return _Described(element)


def model_description(name: str) -> ModelDescription:
    """The fmpy model description of FMU ``name`` (``"plant"``, ``"estimator"`` or
    ``"deflection"``, ``"controller"``), built from the declaration once per process: the
    one object the slaves register from and every reader reads. Shared: do not modify it
    (``copy.deepcopy`` first)."""
    return _described(element_of(name)).md


def variables(name: str, key: str | None = None) -> tuple[ModelVariable, ...]:
    """The model variables of FMU ``name`` of the declared group ``key`` (None: all), in
    value-reference order."""
    described = _described(element_of(name))
    if key is None:
        return tuple(described.md.modelVariables)
    return described.groups[key]


def variable(name: str, variable_name: str) -> ModelVariable:
    """The model variable ``variable_name`` of FMU ``name`` (KeyError: none)."""
    element = element_of(name)
    try:
        return _described(element).by_name[variable_name]
    except KeyError:
        raise KeyError(f"the {element} FMU declares no variable {variable_name!r}") from None


def name_of(name: str, key: str, index=None) -> str:
    """The name of the variable of the declared group ``key`` at ``index`` (a scalar
    group: None) of FMU ``name``, as its model description has it (KeyError: none)."""
    return variable(name, ELEMENTS[element_of(name)][key].name(index)).name


def start_value(v: ModelVariable):
    """The start of ``v`` as a Python value (float, int or bool; None: no start)."""
    if v.start is None:
        return None
    if v.type == "Boolean":
        return v.start in ("true", "1")
    return _PYTHON_TYPES[v.type](v.start)


def xml_start(v: ModelVariable) -> str | None:
    """The start of ``v`` as the built modelDescription.xml writes it (pythonfmu 0.7.0:
    16 significant digits for a Real, ``true``/``false``)."""
    value = start_value(v)
    if value is None:
        return None
    if v.type == "Real":
        return f"{value:.16g}"
    return str(value).lower() if v.type == "Boolean" else str(value)


# ---------------------------------------------------------------------- registration
def register_variable(slave, v: ModelVariable) -> int:
    """Register the model variable ``v`` on a :class:`~turbineshell.fmu.glue.GuardedSlave`
    (which builds its pythonfmu ``Real``/``Integer``/``Boolean``, range-checked against
    ``v``'s min/max when set); returns the value reference, which must be ``v``'s."""
    kind = v.type.lower()
    add = getattr(slave, f"add_{v.causality}_{kind}", None)
    if add is None:
        raise TypeError(f"{v.name}: the FMU glue registers no {v.causality} {v.type}")
    if v.causality == "output":
        vr = add(v.name, v.description)  # its value before the first step: 0 / false
    else:
        args = (v.name, v.description, start_value(v))
        if v.type != "Boolean":
            args += tuple(None if b is None else float(b) for b in (v.min, v.max))
        kwargs = {"tunable": v.variability == "tunable"} if v.causality == "parameter" else {}
        vr = add(*args, **kwargs)
    if vr != v.valueReference:
        raise RuntimeError(f"{v.name} registered at value reference {vr}, declared at "
                           f"{v.valueReference}: register the variables in order")
    return vr


def register_all(slave, name: str) -> dict:
    """Register every variable of :func:`model_description` ``(name)`` on ``slave`` in
    value-reference order; returns the value references by group key (a slice of
    consecutive ones, a scalar group: its one)."""
    described = _described(element_of(name))
    for v in described.md.modelVariables:
        register_variable(slave, v)
    out = {}
    for g in ELEMENTS[element_of(name)]:
        vs = described.groups[g.key]
        out[g.key] = (vs[0].valueReference if g.scalar
                      else slice(vs[0].valueReference, vs[-1].valueReference + 1))
    return out
