"""Interface tables of the FMUs, generated from their model descriptions.

    python -m orchestration.interop.interface_tables          # rewrite the tables
    python -m orchestration.interop.interface_tables --check  # exit 1 if one is out of date

Numbered families (``T_zone_1`` .. ``T_zone_20``) are folded into one row.
The tables sit in each component README between the markers
``<!-- interface:begin -->`` and ``<!-- interface:end -->``, and all three in
``docs/fmus.md`` (*Using the FMUs in your simulator*), between
``<!-- interface:NAME:begin -->`` and ``<!-- interface:NAME:end -->``. The top-level
README links to them and holds none.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from fmpy import read_model_description

from orchestration.interop.fmus import FMU_SOURCES, REPO_ROOT, ensure_built

BEGIN, END = "<!-- interface:begin -->", "<!-- interface:end -->"
_FAMILY = re.compile(r"^(.*?)(\d+)$")


def _fold(variables):
    """Group ``name_<k>`` variables with the same description pattern."""
    rows = []
    for v in variables:
        m = _FAMILY.match(v.name)
        key = (m.group(1) if m else v.name, v.causality, v.variability, v.type, v.unit)
        pattern = re.sub(r"\d+", "#", v.description or "")
        if m and rows and rows[-1]["key"] == key and rows[-1]["pattern"] == pattern:
            rows[-1]["indices"].append(int(m.group(2)))
            rows[-1]["starts"].add(v.start)
            rows[-1]["last_description"] = v.description or ""
            continue
        rows.append({"key": key, "pattern": pattern, "var": v,
                     "indices": [int(m.group(2))] if m else [], "starts": {v.start},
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


def table(fmu: Path) -> str:
    """Markdown table of one FMU's variables."""
    md = read_model_description(str(fmu))
    lines = [f"Generated from `{fmu.name}` "
             "(`python -m orchestration.interop.interface_tables`).", "",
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
    return f"<!-- interface:{name}:begin -->", f"<!-- interface:{name}:end -->"


def render(text: str, body: str, name: str | None = None) -> str:
    """``text`` with the block between the markers replaced by ``body``."""
    begin, end = markers(name)
    if begin not in text or end not in text:
        raise ValueError(f"markers {begin} / {end} not found")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body}\n{end}{tail}"


def targets(fmus: dict[str, Path]):
    """``(README path, marker name or None, FMU path)`` for every table to keep current."""
    for name, fmu in fmus.items():
        yield readme_path(name), None, fmu
        yield REPO_ROOT / "docs" / "fmus.md", name, fmu


def main(argv=None) -> int:
    """Command-line entry point: regenerate (or, with --check, check) the tables."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.interop.interface_tables")
    parser.add_argument("--check", action="store_true", help="only check, exit 1 if stale")
    args = parser.parse_args(argv)
    fmus = ensure_built()
    stale = []
    for path, name, fmu in targets(fmus):
        old = path.read_text()
        new = render(old, table(fmu), name)
        if new != old:
            stale.append(f"{path.relative_to(REPO_ROOT)}" + (f" ({name})" if name else ""))
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print("interface tables out of date: " + ", ".join(map(str, stale)), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
