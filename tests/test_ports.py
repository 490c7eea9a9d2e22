"""One declaration of each FMU (``turbineshell.fmu.interface``, issue 22), its fmpy
``ModelDescription`` (``turbineshell.fmu.descriptions``), and the closed loop's wiring
(``turbineshell.fmu.wiring``).

The slaves register every variable from the model description, the master, the system
files, the results files and the fault injection take their names from the
declaration; the files generated from it are current; the slaves (without a build) and
the built FMUs declare exactly what it says.
"""

from __future__ import annotations

import ast
import importlib.util
import math
import re
import xml.etree.ElementTree as ET
import zipfile
from collections import Counter

import attrs
import pytest
from fmpy import read_model_description
from fmpy.model_description import ModelDescription

from orchestration.interop.fmus import FMU_SOURCES, REPO_ROOT
from orchestration.interop.interface_tables import declared_files
from orchestration.interop.ssp import ELEMENTS as SYSTEM_ELEMENTS
from orchestration.interop.ssp import closed_loop_connections, osp_connections, ssd_sources
from turbineshell.core import PlantConditions
from turbineshell.fmu import descriptions, interface, wiring
from turbineshell.fmu.build import KNOWN_UNITS, postprocess_model_description
from turbineshell.fmu.interface import CONTROLLER, ELEMENTS, ESTIMATOR, PLANT
from turbineshell.fmu.wiring import LINKS

#: Name patterns that only the declaration may spell.
PATTERNS = ("heater_cmd_", "T_zone_", "isolate_", "T_blanket_", "P_heater_", "y_est_",
            "T_upper_", "T_end_")
DECLARATION = REPO_ROOT / "src" / "turbineshell" / "fmu" / "interface.py"
#: Words that contain a pattern but name no FMU variable (the core's argument y_est_m).
NOT_FMU_NAMES = re.compile(r"\by_est_m\b")


def _sources():
    for root in ("src", "orchestration", "fmus"):
        yield from sorted((REPO_ROOT / root).rglob("*.py"))


def _docstrings(tree) -> set[int]:
    """ids of the docstring constants of a module and its classes and functions."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def test_no_port_name_literal_outside_the_declaration():
    """No string literal (f-string parts included; docstrings and comments aside) of
    src/, orchestration/ or the slave scripts spells a declared name pattern."""
    found = []
    for path in _sources():
        if path == DECLARATION:
            continue
        tree = ast.parse(path.read_text(), str(path))
        docs = _docstrings(tree)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and id(node) not in docs):
                text = NOT_FMU_NAMES.sub("", node.value)
                hits = [p for p in PATTERNS if p in text]
                if hits:
                    found.append(f"{path.relative_to(REPO_ROOT)}:{node.lineno}: {hits}")
    assert not found, "\n".join(found)


def test_the_generated_files_are_current():
    """docs/fmus.md's wiring table, the OSP-IS configuration and the SSD are what the
    declaration generates (python -m orchestration.interop.interface_tables)."""
    stale = [str(path.relative_to(REPO_ROOT)) for path, text in declared_files().items()
             if path.read_text() != text]
    assert not stale, f"regenerate with python -m orchestration.interop.interface_tables: {stale}"


def test_the_system_files_carry_the_declared_wiring():
    declared = [(s, a, e, b) for s, a, e, b, _ in wiring.connections()]
    assert osp_connections() == declared
    assert [(c.start_element, c.start_connector, c.end_element, c.end_connector)
            for c in closed_loop_connections()] == declared
    assert set(ssd_sources()) == set(ELEMENTS)


def test_the_loop_includes_the_cutout_and_the_contactors():
    """The two links docs/fmus.md once omitted (stuck_on:7 then gives 367 %, not 19.6 %)."""
    pairs = {(s, a, e, b) for s, a, e, b, _ in wiring.connections()}
    for z in interface.ZONES:
        assert ("plant", PLANT["T_blanket"].name(z), "controller",
                CONTROLLER["T_blanket"].name(z)) in pairs
        assert ("controller", CONTROLLER["isolate"].name(z), "plant",
                PLANT["isolate"].name(z)) in pairs


def test_links_join_outputs_to_inputs_of_the_same_type_and_unit():
    fed = []
    for link in LINKS:
        src, dst = link.source(), link.target()
        assert (src.causality, dst.causality) == ("output", "input"), link
        assert src.type == dst.type and src.si_unit == dst.si_unit, link
        assert len(link.start_indices) == len(link.end_indices), link
        fed += [(link.end, b) for _, b in link.pairs()]
    assert len(fed) == len(set(fed)), "an input fed twice"
    # every input of the plant and the controller is wired but an operator's (the
    # supervisor's reset); the estimator's end nodes (estimated from the zones) are not
    for element in ("plant", "controller"):
        for group in ELEMENTS[element].of("input"):
            names = {(element, n) for n in group.names()}
            if (element, group.key) in interface.OPERATOR_INPUTS:
                assert not names & set(fed), group.key
            else:
                assert names <= set(fed), group.key
    ends = {ESTIMATOR[k].name(j) for k in ("T_upper", "T_lower") for j in (0, 11)}
    assert {b for e, b in fed if e == "estimator"} == (
        set(ESTIMATOR["T_upper"].names() + ESTIMATOR["T_lower"].names()) - ends)


def test_declaration_shape():
    assert [g.key for g in PLANT if g.index is None and g.variability == "tunable"] == list(
        PlantConditions.scalar_factor_names())
    for name in interface.PLANT_ZONE_CONDITIONS:
        assert PLANT[name].index == "zone" and name in PlantConditions.__dataclass_fields__
    assert PLANT["T_zone"].names()[6] == "T_zone_7"
    assert CONTROLLER["gain"].name((2, 3)) == "K_2_3"
    assert CONTROLLER["gain"].names()[:2] == ["K_1_1", "K_1_2"]  # row-major
    assert ESTIMATOR["dT_element"].names() == [f"dT_element_{e}" for e in range(1, 6)]
    assert PLANT["T_upper"].names()[0] == "T_upper_0" and len(PLANT["T_upper"].names()) == 12
    assert PLANT["T_zone"].describe(17) == (
        "Thermocouple (shell element) temperature of zone 17 (lower half, station 7 from "
        "the turbine end) [K]")
    assert SYSTEM_ELEMENTS.keys() == ELEMENTS.keys()
    for element, ports in ELEMENTS.items():
        assert FMU_SOURCES[SYSTEM_ELEMENTS[element]][1] == ports.model


def test_display_units_are_the_builds():
    for ports in ELEMENTS.values():
        for g in ports:
            if g.si_unit is None:
                continue
            displays = KNOWN_UNITS.get(g.si_unit, ({}, []))[1]  # unknown: no display
            expected = displays[0][0] if displays and "," not in g.unit else None
            assert g.display_unit == expected, g.key


def test_one_model_description_per_fmu():
    """``model_description`` gives one fmpy ModelDescription per FMU, built once, with
    every variable at consecutive value references from 0 in declaration order, each in
    exactly one declared group, and unit definitions for every unit used."""
    for element, ports in ELEMENTS.items():
        md = descriptions.model_description(element)
        assert isinstance(md, ModelDescription)
        assert md is descriptions.model_description(ports.model)  # built once, shared
        assert md.modelName == md.coSimulation.modelIdentifier == ports.model
        assert [v.valueReference for v in md.modelVariables] == list(
            range(len(md.modelVariables)))
        assert [v for g in ports for v in descriptions.variables(element, g.key)] == (
            md.modelVariables)
        for g in ports:
            assert [v.name for v in descriptions.variables(element, g.key)] == g.names()
        units = {u.name for u in md.unitDefinitions}
        assert {v.unit for v in md.modelVariables if v.unit} <= units
        assert [u.variable for u in md.outputs] == [
            v for v in md.modelVariables if v.causality == "output"]
        for v in md.modelVariables:
            assert descriptions.variable(element, v.name) is v
            assert (v.start is None) == (v.causality == "output"), v.name
            assert v.initial == ("calculated" if v.causality == "output" else "exact")
    assert descriptions.model_description("deflection") is descriptions.model_description(
        "estimator")
    assert descriptions.name_of("controller", "gain", (2, 3)) == "K_2_3"
    assert descriptions.name_of("plant", "T_rotor") == "T_rotor"
    with pytest.raises(KeyError):
        descriptions.name_of("plant", "T_zone", 21)
    with pytest.raises(KeyError, match="no variable"):
        descriptions.variable("plant", "no_such_variable")


#: Base-unit exponents of the symbols the unit names are written with.
_SYMBOLS = {"kg": {"kg": 1}, "m": {"m": 1}, "mm": {"m": 1}, "s": {"s": 1}, "K": {"K": 1},
            "degC": {"K": 1}, "W": {"kg": 1, "m": 2, "s": -3}, "J": {"kg": 1, "m": 2, "s": -2},
            "Pa": {"kg": 1, "m": -1, "s": -2}, "h": {"s": 1}}


def _dimension(unit: str) -> dict[str, int]:
    """The base-unit exponents a unit name spells (``"W/(m2.K)"``: kg s-3 K-1)."""
    numerator, _, denominator = unit.partition("/")
    out = Counter()
    for part, sign in ((numerator, 1), (denominator.strip("()"), -1)):
        for token in part.split("."):
            if token in ("", "1"):
                continue
            symbol, power = re.fullmatch(r"([A-Za-z]+?)(-?\d*)", token).groups()
            for base, exponent in _SYMBOLS[symbol].items():
                out[base] += sign * int(power or 1) * exponent
    return {k: v for k, v in out.items() if v}


def test_the_unit_definitions_are_dimensionally_consistent():
    """Every unit of the declaration's table (which the FMU build writes too) has the SI
    base-unit exponents its name spells, in base units FMI 2.0 knows, and its display
    units have the same dimension; the standard units are in the table."""
    for unit, (base, displays) in interface.UNIT_DEFINITIONS.items():
        assert base == _dimension(unit), unit
        assert set(base) <= set(interface.BASE_UNITS), unit
        for display, _, _ in displays:
            assert _dimension(display) == base, (unit, display)
    assert set(interface.STANDARD_UNITS) <= set(interface.UNIT_DEFINITIONS)


def _relative_quantities(xml: bytes) -> set[str]:
    """Names of the Real variables with relativeQuantity="true" (fmpy 0.3.32 does not
    read the attribute)."""
    root = ET.fromstring(xml)
    return {sv.get("name") for sv in root.iter("ScalarVariable")
            if sv.find("Real") is not None and sv.find("Real").get("relativeQuantity") == "true"}


def _unit(u) -> tuple:
    return (u.name, None if u.baseUnit is None else attrs.asdict(u.baseUnit),
            [(d.name, d.factor, d.offset) for d in u.displayUnits])


def _differences(declared: ModelDescription, actual: ModelDescription, xml: bytes) -> list[str]:
    """How the declared model description differs from ``actual`` (fmpy's reading of the
    modelDescription.xml ``xml``), GUID and generation date aside: the model-level
    attributes, the unit definitions, the model structure and every variable's name,
    value reference, causality, variability, initial, type, description, unit, display
    unit, relativeQuantity, start (as the XML writes it) and min/max (where the XML has
    them: pythonfmu 0.7.0 writes none, the glue enforces the declared range, see
    test_the_slaves_register_the_model_description)."""
    out = []

    def check(what, mine, theirs):
        if mine != theirs:
            out.append(f"{what}: declared {mine!r}, XML {theirs!r}")

    for attr in ("fmiVersion", "modelName", "description", "author", "version",
                 "generationTool", "variableNamingConvention", "numberOfEventIndicators"):
        check(attr, getattr(declared, attr), getattr(actual, attr))
    check("CoSimulation", attrs.asdict(declared.coSimulation),
          attrs.asdict(actual.coSimulation))
    check("DefaultExperiment", attrs.asdict(declared.defaultExperiment),
          attrs.asdict(actual.defaultExperiment))
    check("LogCategories", [attrs.asdict(c) for c in declared.logCategories],
          [attrs.asdict(c) for c in actual.logCategories])
    check("UnitDefinitions", [_unit(u) for u in declared.unitDefinitions],
          [_unit(u) for u in actual.unitDefinitions])
    for what in ("outputs", "initialUnknowns", "derivatives"):
        check(what, [u.variable.name for u in getattr(declared, what)],
              [u.variable.name for u in getattr(actual, what)])
    check("variables", [v.name for v in declared.modelVariables],
          [v.name for v in actual.modelVariables])
    for mine, theirs in zip(declared.modelVariables, actual.modelVariables, strict=False):
        for attr in ("valueReference", "causality", "variability", "initial", "type",
                     "description", "unit", "displayUnit"):
            check(f"{mine.name}.{attr}", getattr(mine, attr), getattr(theirs, attr))
        check(f"{mine.name}.start", descriptions.xml_start(mine), theirs.start)
        for attr in ("min", "max"):
            if getattr(theirs, attr) is not None:
                check(f"{mine.name}.{attr}", float(getattr(mine, attr)),
                      float(getattr(theirs, attr)))
    check("relativeQuantity", {v.name for v in declared.modelVariables if v.relativeQuantity},
          _relative_quantities(xml))
    return out


def _slave(element: str):
    """A fresh instance of an element's slave class, loaded as the FMU loads it."""
    script, model = FMU_SOURCES[SYSTEM_ELEMENTS[element]]
    spec = importlib.util.spec_from_file_location(script.stem, script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, model)(instance_name="test", resources="", visible=False)


@pytest.mark.parametrize("element", sorted(ELEMENTS))
def test_the_slaves_register_the_model_description(element, tmp_path):
    """Each slave, instantiated in Python (no build), registers every variable of its
    model description and nothing else: the pythonfmu variable (name, type, causality,
    variability, description) at the declared value reference, the declared start as its
    value, and the range the glue checks a set value against (the declared min/max;
    0..1 for a settable Boolean, none for an output); and the model description the
    build would write from it (pythonfmu's XML, post-processed) is the declared one."""
    md = descriptions.model_description(element)
    slave = _slave(element)
    assert len(slave.vars) == len(slave._meta) == len(md.modelVariables)
    kinds = {"Real": 0, "Integer": 1, "Boolean": 2}
    for v in md.modelVariables:
        var = slave.vars[v.valueReference]
        assert (type(var).__name__, var.name, var.value_reference, var.description,
                var.causality.name, var.variability.name) == (
            v.type, v.name, v.valueReference, v.description, v.causality, v.variability)
        name, kind, causality, variability, lo, hi = slave._meta[v.valueReference]
        assert (name, kind, causality, variability) == (
            v.name, kinds[v.type], v.causality, v.variability)
        if v.type == "Boolean" and v.causality != "output":
            expected = (0.0, 1.0)
        else:
            expected = tuple(b if m is None else float(m)
                             for m, b in ((v.min, -math.inf), (v.max, math.inf)))
        assert (lo, hi) == expected, v.name
        if v.causality != "output":
            assert slave.values[v.valueReference] == descriptions.start_value(v), v.name
    options = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}
    xml = postprocess_model_description(ET.tostring(slave.to_xml(options), encoding="UTF-8"))
    path = tmp_path / "modelDescription.xml"
    path.write_bytes(xml)
    assert _differences(md, read_model_description(str(path)), xml) == []


@pytest.fixture(scope="module")
def built():
    from orchestration.interop.fmus import ensure_built

    return ensure_built()


@pytest.mark.slow
@pytest.mark.parametrize("element", sorted(ELEMENTS))
def test_the_built_fmus_have_the_declared_model_description(built, element):
    """The built FMU's modelDescription.xml is the declared model description: every
    variable's name, value reference, causality, variability, initial, type, description,
    unit, display unit, start and min/max (see :func:`_differences`), the unit
    definitions, the default experiment, the co-simulation capabilities and the model
    structure."""
    fmu = built[SYSTEM_ELEMENTS[element]]
    with zipfile.ZipFile(fmu) as z:
        xml = z.read("modelDescription.xml")
    actual = read_model_description(str(fmu))
    assert actual.guid and actual.generationDateAndTime  # the build's, not declared
    assert _differences(descriptions.model_description(element), actual, xml) == []
