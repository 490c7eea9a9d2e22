"""One declaration of each FMU's ports (``turbineshell.fmu.interface``, issue 22).

The slaves register their ports from it, the master, the system files, the results
files and the fault injection take their names from it; the files generated from it
are current; the built FMUs declare exactly what it says.
"""

from __future__ import annotations

import ast
import importlib.util
import math
import re

import pytest

from orchestration.interop.fmus import FMU_SOURCES, REPO_ROOT
from orchestration.interop.interface_tables import declared_files
from orchestration.interop.ssp import ELEMENTS as SYSTEM_ELEMENTS
from orchestration.interop.ssp import closed_loop_connections, osp_connections, ssd_sources
from turbineshell.core import PlantConditions
from turbineshell.fmu import interface
from turbineshell.fmu.build import KNOWN_UNITS
from turbineshell.fmu.interface import CONTROLLER, ELEMENTS, ESTIMATOR, LINKS, PLANT

#: Name patterns that only the declaration may spell.
PATTERNS = ("heater_cmd_", "T_zone_", "isolate_", "T_blanket_", "P_heater_", "y_est_",
            "T_upper_")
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
    declared = [(s, a, e, b) for s, a, e, b, _ in interface.connections()]
    assert osp_connections() == declared
    assert [(c.start_element, c.start_connector, c.end_element, c.end_connector)
            for c in closed_loop_connections()] == declared
    assert set(ssd_sources()) == set(ELEMENTS)


def test_the_loop_includes_the_cutout_and_the_contactors():
    """The two links docs/fmus.md once omitted (stuck_on:7 then gives 367 %, not 19.6 %)."""
    pairs = {(s, a, e, b) for s, a, e, b, _ in interface.connections()}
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
    # every input of the plant and the controller is wired; the estimator's end nodes
    # (estimated from the zones) are not
    for element in ("plant", "controller"):
        for group in ELEMENTS[element].of("input"):
            assert {(element, n) for n in group.names()} <= set(fed), group.key
    ends = {ESTIMATOR[k].name(j) for k in ("T_upper", "T_lower") for j in (0, 11)}
    assert {b for e, b in fed if e == "estimator"} == (
        set(ESTIMATOR["T_upper"].names() + ESTIMATOR["T_lower"].names()) - ends)


def test_declaration_shape():
    assert [g.key for g in PLANT if g.index is None and g.causality == "parameter"] == list(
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


def _slave(element: str):
    """A fresh instance of an element's slave class, loaded as the FMU loads it."""
    script, model = FMU_SOURCES[SYSTEM_ELEMENTS[element]]
    spec = importlib.util.spec_from_file_location(script.stem, script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, model)(instance_name="test", resources="", visible=False)


@pytest.mark.parametrize("element", sorted(ELEMENTS))
def test_the_slaves_register_the_declared_ranges(element):
    """The range each slave checks its declared inputs and parameters against (the model
    description does not carry it)."""
    meta = {m[0]: m for m in _slave(element)._meta}
    kinds = {"Real": 0, "Integer": 1, "Boolean": 2}
    for group in ELEMENTS[element]:
        if group.type == "Boolean" and group.causality != "output":
            expected = (0.0, 1.0)
        elif group.range is None or group.causality == "output":
            expected = (-math.inf, math.inf)
        else:
            expected = group.range
        for name in group.names():
            _, kind, causality, variability, lo, hi = meta[name]
            assert (kind, causality, variability) == (
                kinds[group.type], group.causality, group.variability), name
            assert (lo, hi) == expected, name


@pytest.fixture(scope="module")
def built():
    from orchestration.interop.fmus import ensure_built

    return ensure_built()


@pytest.mark.slow
@pytest.mark.parametrize("element", sorted(ELEMENTS))
def test_the_built_fmus_declare_what_the_declaration_says(built, element):
    """Every declared variable as the built model description has it: causality,
    variability, type, unit, display unit and description; each group at
    consecutive value references, the groups in declaration order (the ports, and the
    plant's conditions, in one run); the plant's condition parameters' start values."""
    from fmpy import read_model_description

    md = read_model_description(str(built[SYSTEM_ELEMENTS[element]]))
    variables = {v.name: v for v in md.modelVariables}
    ports = ELEMENTS[element]
    runs = []
    for group in ports:
        vrs = []
        for i in group.indices:
            name = group.name(i)
            v = variables[name]
            assert (v.causality, v.variability, v.type) == (
                group.causality, group.variability, group.type), name
            assert v.description == group.describe(i), name
            assert v.unit == group.si_unit, name
            assert v.displayUnit == group.display_unit, name
            if element == "plant" and group.causality != "output":
                assert str(v.start).lower() == str(group.start).lower() or math.isclose(
                    float(v.start), float(group.start)), name
            vrs.append(v.valueReference)
        assert vrs == list(range(vrs[0], vrs[0] + len(vrs))), group.key
        runs.append((vrs[0], vrs[-1]))
    assert runs == sorted(runs)
    contiguous = ports.groups if element != "controller" else (
        ports.of("input") + ports.of("output"))
    first = [r for g, r in zip(ports, runs, strict=True) if g in contiguous]
    assert all(b[0] == a[1] + 1 for a, b in zip(first, first[1:], strict=False))
    assert first[0][0] == 0
