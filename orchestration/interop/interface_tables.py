"""Interface tables of the FMUs and the closed loop's system files, all generated.

    python -m orchestration.interop.interface_tables          # rewrite them
    python -m orchestration.interop.interface_tables --check  # exit 1 if one is out of date

Everything here is generated from the declaration, :mod:`turbineshell.fmu.interface`
(no FMU needed):

* from each FMU's model description
  (:func:`turbineshell.fmu.descriptions.model_description`, which the slaves register from
  and ``tests/test_ports.py`` compares with the built FMUs' ``modelDescription.xml``):
  the interface tables. Numbered families (``name_1`` .. ``name_20``) are folded into one
  row. The tables sit in each component README between the markers
  ``<!-- interface:begin -->`` and ``<!-- interface:end -->``, and all three in
  ``docs/fmus.md`` (*Using the FMUs in your simulator*), between
  ``<!-- interface:NAME:begin -->`` and ``<!-- interface:NAME:end -->``. The top-level
  README links to them and holds none;
* from the declared wiring (:data:`turbineshell.fmu.wiring.LINKS`): the wiring table
  of ``docs/fmus.md`` (between ``<!-- wiring:begin -->`` and ``<!-- wiring:end -->``),
  ``systems/osp/OspSystemStructure.xml`` and ``systems/ssp/SystemStructure.ssd``
  (:func:`orchestration.interop.ssp.generated_systems`, from the model descriptions too).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from orchestration.interop.fmus import FMU_SOURCES, REPO_ROOT
from turbineshell.fmu import descriptions, interface, wiring

BEGIN, END = "<!-- interface:begin -->", "<!-- interface:end -->"
WIRING = "wiring"
FMUS_DOC = REPO_ROOT / "docs" / "fmus.md"
_FAMILY = re.compile(r"^(.*?)(\d+)$")


def _fold(variables):
    """Group ``name_<k>`` variables with the same description pattern."""
    rows = []
    for v in variables:
        m = _FAMILY.match(v.name)
        key = (m.group(1) if m else v.name, v.causality, v.variability, v.type, v.unit)
        pattern = re.sub(r"\d+", "#", v.description or "")
        start = descriptions.xml_start(v)
        if m and rows and rows[-1]["key"] == key and rows[-1]["pattern"] == pattern:
            rows[-1]["indices"].append(int(m.group(2)))
            rows[-1]["starts"].add(start)
            rows[-1]["last_description"] = v.description or ""
            continue
        rows.append({"key": key, "pattern": pattern, "var": v,
                     "indices": [int(m.group(2))] if m else [], "starts": {start},
                     "last_description": v.description or ""})
    return rows


def _merge_descriptions(first: str, last: str) -> str:
    """``first`` with every number that differs in ``last`` replaced by ``#``."""
    a, b = re.split(r"(\d+)", first), re.split(r"(\d+)", last)
    if len(a) != len(b):
        return first
    return "".join("#" if x != y and x.isdigit() else x for x, y in zip(a, b, strict=True))


def _name(row) -> str:
    prefix, idx = row["key"][0], row["indices"]
    if len(idx) <= 1:
        return row["var"].name
    return f"{prefix}{{{idx[0]}..{idx[-1]}}}"


def table(name: str) -> str:
    """Markdown table of the variables of FMU ``name`` (a key of
    :data:`~orchestration.interop.fmus.FMU_SOURCES`), from its model description; starts
    as the built FMU's modelDescription.xml writes them."""
    md = descriptions.model_description(name)
    lines = ["Generated from `turbineshell.fmu.descriptions.model_description"
             f'("{interface.element_of(name)}")`, the model description of '
             f"`{md.modelName}.fmu` (`python -m orchestration.interop.interface_tables`).", "",
             "| variable | causality | variability | type | unit | start | description |",
             "|---|---|---|---|---|---|---|"]
    for row in _fold(md.modelVariables):
        v = row["var"]
        start = ", ".join(sorted(s for s in row["starts"] if s is not None)) or ""
        if len(row["starts"]) > 3:
            start = "(per entry)"
        desc = _merge_descriptions(v.description or "", row["last_description"])
        desc = desc.replace("|", "\\|")
        unit = v.unit or ("-" if v.type == "Real" else "")
        if v.displayUnit:
            unit += f" (display {v.displayUnit})"
        lines.append(f"| `{_name(row)}` | {v.causality} | {v.variability} | {v.type} | {unit} "
                     f"| {start} | {desc} |")
    return "\n".join(lines)


def readme_path(name: str) -> Path:
    """The README that holds the interface table of FMU ``name``."""
    return FMU_SOURCES[name][0].parent / "README.md"


def markers(name: str | None = None) -> tuple[str, str]:
    """Begin and end markers, plain (component README) or named (docs/fmus.md)."""
    if name is None:
        return BEGIN, END
    if name == WIRING:
        return "<!-- wiring:begin -->", "<!-- wiring:end -->"
    return f"<!-- interface:{name}:begin -->", f"<!-- interface:{name}:end -->"


def _span(group, indices) -> str:
    """```T_zone_1..10``` for a run of consecutive indices of a group."""
    first, last = indices[0], indices[-1]
    if group.scalar:
        return f"`{group.name()}`"
    if len(indices) == 1:
        return f"`{group.name(first)}`"
    assert list(indices) == list(range(first, last + 1)), indices
    return f"`{group.pattern.format(**{group.index: f'{first}..{last}'})}`"


def wiring_table() -> str:
    """Markdown table of the closed loop's links (:data:`turbineshell.fmu.wiring.LINKS`)."""
    lines = ["Generated from `turbineshell.fmu.wiring.LINKS` "
             "(`python -m orchestration.interop.interface_tables`).", "",
             "| from (output) | to (input) | what |", "|---|---|---|"]
    for link in wiring.LINKS:
        kind = f" ({link.type})" if link.type != "Real" else ""
        lines.append(f"| {link.start} {_span(link.source(), link.start_indices)}{kind} "
                     f"| {link.end} {_span(link.target(), link.end_indices)} | {link.note} |")
    return "\n".join(lines)


def declared_files() -> dict[Path, str]:
    """Every generated file (its whole new text), all from the declaration: the interface
    tables of the component READMEs and of docs/fmus.md, the wiring table of
    docs/fmus.md, the OSP-IS configuration and the SSD."""
    from orchestration.interop.ssp import generated_systems

    files: dict[Path, str] = {}
    for path, marker, name in targets():
        text = files.get(path, path.read_text() if path.is_file() else "")
        files[path] = render(text, wiring_table() if marker == WIRING else table(name), marker)
    files.update(generated_systems())
    return files


def render(text: str, body: str, name: str | None = None) -> str:
    """``text`` with the block between the markers replaced by ``body``."""
    begin, end = markers(name)
    if begin not in text or end not in text:
        raise ValueError(f"markers {begin} / {end} not found")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body}\n{end}{tail}"


def targets():
    """``(file, marker name or None, FMU key or None)`` of every generated table."""
    for name in FMU_SOURCES:
        yield readme_path(name), None, name
    yield FMUS_DOC, WIRING, None
    for name in FMU_SOURCES:
        yield FMUS_DOC, name, name


def main(argv=None) -> int:
    """Command-line entry point: regenerate (or, with --check, check) the generated files."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.interop.interface_tables")
    parser.add_argument("--check", action="store_true", help="only check, exit 1 if stale")
    args = parser.parse_args(argv)
    stale = []
    for path, new in declared_files().items():
        if not path.is_file() or path.read_text() != new:
            stale.append(f"{path.relative_to(REPO_ROOT)}")
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print("generated files out of date: " + ", ".join(map(str, stale)), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
