"""The measured numbers the README and the docs quote, written from the committed result
files, so that no page carries a hand-copied number.

    python -m orchestration.case.docs_numbers            # rewrite the generated blocks
    python -m orchestration.case.docs_numbers --check    # exit 1 if a page differs

A generated block sits between ``<!-- numbers:NAME -->`` and ``<!-- /numbers:NAME -->``
in a Markdown page; everything outside the markers is the page's own prose. The
sources are the campaign tables in ``docs/campaign/`` (written by ``campaign
report``): Table 1 of ``campaigns/paper.toml`` for each controller, and the
thermocouple study of ``campaigns/sensors.toml``; and the benchmark figures in
``docs/benchmarks/`` (written by the benchmarks' ``--json``).

Exit status: 0 written or up to date, 1 ``--check`` found a page that differs, 2 bad
arguments or a missing source file.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

from orchestration.case import bench_numbers

REPO = Path(__file__).resolve().parents[2]
CAMPAIGN = REPO / "docs" / "campaign"
#: Benchmark figures kept by the benchmarks' ``--json`` (docs/benchmarks.md).
BENCHMARKS = REPO / "docs" / "benchmarks"
EXIT_OK, EXIT_DIFFERS, EXIT_USAGE = 0, 1, 2

#: Table 1's rows as the pages name them, by the campaign's row name.
TABLE1_ROWS = {
    "1 failed": "1 failed", "2 failed": "2 failed", "3 failed": "3 failed",
    "4 failed": "4 failed", "5 failed": "5 failed", "1 stuck on": "1 stuck on",
    "2 stuck on": "2 stuck on (both closed)",
    "1 stuck on + 1 stuck off": "2 stuck (one closed, one open)",
    "2 air gaps": "2 air gaps", "lower losses x6": "lower losses ×6",
    "lower losses x7": "lower losses ×7",
}
#: The thermocouple study's kinds of fault, each the campaign rows it covers and the
#: robust controller's detection (from the rows' first detection times,
#: docs/sensors.md).
SENSOR_KINDS = {
    "none (nominal, 200 draws)": (
        ["nominal"], "no false alarm (also none in 1000 held-out draws)"),
    "one open": (["1 open @5h", "1 open @100h"], "at the onset sample"),
    "two open (190 pairs)": (["2 open @5h"], "at the onset sample"),
    "one stuck": (["1 stuck @5h", "1 stuck @100h"], "10 min after the onset"),
    "one biased ±5 K / ±20 K": (
        ["bias +5 K @5h", "bias -5 K @5h", "bias +5 K @100h", "bias -5 K @100h",
         "bias +20 K @5h", "bias -20 K @5h"], "at the onset sample"),
    "one drifting 0.1 to 5 K/h, either way": (
        ["drift +0.1 K/h @5h", "drift -0.1 K/h @5h", "drift +0.5 K/h @5h",
         "drift -0.5 K/h @5h", "drift +1 K/h @5h", "drift -1 K/h @5h", "drift +1 K/h @100h",
         "drift -5 K/h @5h", "drift +5 K/h @5h"], None),
    "one blanket thermocouple open or stuck": (
        ["blanket open @5h", "blanket stuck @5h", "blanket stuck @100h"],
        "at the onset sample (open) or within 10 min (stuck): the cutout fails safe"),
    "one blanket thermocouple biased (±5 K, -30 K, from t = 0 -300 K, +30 K)": (
        ["blanket bias +5 K @5h", "blanket bias -5 K @5h", "blanket bias -30 K @100h",
         "blanket bias -300 K", "blanket bias +30 K"], None),
    "a failed heater and a drifting thermocouple (+1 K/h), 380 pairs": (
        ["failed + drift +1 K/h @5h"], None),
    "a relay stuck closed and an open thermocouple, 380 pairs": (
        ["stuck closed + open @5h"], None),
    "a failed heater and a blanket thermocouple 30 K low, 380 pairs": (
        ["failed + blanket bias -30 K @5h"], None),
    "a half's insulation lost at 50 h (losses x7, lower or upper; no sensor fault)": (
        ["lower losses x7 @50h", "upper losses x7 @50h"], None),
}
#: The rows of plant changes the supervisor is for (the detection cell: what it did).
SUPERVISED = ("a half's insulation lost at 50 h (losses x7, lower or upper; no sensor "
              "fault)",)
ABRUPT_SINGLE = ("one open", "one stuck", "one biased ±5 K / ±20 K")
#: The drift rows' rates [K/h] for the detection cell (the slowest and the fastest).
DRIFT_ROWS = {0.1: ["drift +0.1 K/h @5h", "drift -0.1 K/h @5h"],
              5.0: ["drift -5 K/h @5h", "drift +5 K/h @5h"]}


def read_table(path: Path) -> dict[str, dict[str, str]]:
    """A campaign table (``table1.csv`` written by ``campaign report``) by row name."""
    try:
        with path.open(newline="") as f:
            return {row["row"]: row for row in csv.DictReader(f)}
    except OSError as err:
        raise SystemExit(_usage(f"cannot read {path}: {err.strerror or err}")) from None


def _usage(message: str) -> int:
    print(f"docs_numbers: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _pct(row: dict, column: str = "worst_pct") -> float:
    return float(row[column])


def _cell(value: float, paper: float | None = None) -> str:
    """One decimal; bold where at or below the paper's value."""
    text = f"{value:.1f}"
    return f"**{text}**" if paper is not None and value <= paper else text


def table1_readme(paper: dict, robust: dict, no_contactors: dict) -> str:
    """The README's Table 1: the worst case of each row, both controllers."""
    lines = ["| case | paper | `paper` controller | `robust` | `robust` without contactors |",
             "|---|---|---|---|---|"]
    for key, label in TABLE1_ROWS.items():
        target = float(robust[key]["paper_pct"])
        extra = _cell(_pct(no_contactors[key])) if key in no_contactors else ""
        lines.append(f"| {label} | {target:g} | {_cell(_pct(paper[key]))} | "
                     f"{_cell(_pct(robust[key]), target)} | {extra} |".replace("|  |", "| |"))
    return "\n".join(lines)


def table1_results(paper: dict, robust: dict, no_contactors: dict) -> str:
    """``docs/results.md``'s Table 1: worst cases and median relay operations."""
    lines = ["| case | paper | `paper` controller: worst % | ops | `robust`: worst % | ops | "
             "`robust`, no contactors: worst % |", "|---|---|---|---|---|---|---|"]
    for key, label in TABLE1_ROWS.items():
        target = float(robust[key]["paper_pct"])
        extra = _cell(_pct(no_contactors[key])) if key in no_contactors else ""
        ops = [f"{float(t[key]['median_relay_operations_total']):.0f}" for t in (paper, robust)]
        lines.append(f"| {label} | {target:g} | {_cell(_pct(paper[key]))} | {ops[0]} | "
                     f"{_cell(_pct(robust[key]), target)} | {ops[1]} | {extra} |".replace(
                         "|  |", "| |"))
    return "\n".join(lines)


def _worst_row(table: dict, rows: list[str]) -> dict:
    return max((table[r] for r in rows), key=_pct)


def sensors_readme(paper: dict, robust: dict) -> str:
    """The README's thermocouple table: per kind, the worst scenario of its worst row
    (that row's median), both controllers, and the robust controller's detection."""
    lines = ["| thermocouple fault | `paper` | `robust` | detected (robust) |",
             "|---|---|---|---|"]
    for label, (rows, detected) in SENSOR_KINDS.items():
        cells = []
        for table in (paper, robust):
            row = _worst_row(table, rows)
            cells.append(f"{_pct(row):.1f} ({_pct(row, 'median_pct'):.1f})")
        if detected is None:
            detected = (_drift_detection(robust, rows) if label.startswith("one drifting")
                        else _supervised(robust, rows) if label in SUPERVISED
                        else _missed(robust, rows))
        lines.append(f"| {label} | {cells[0]} | {cells[1]} | {detected} |")
    nominal = _pct(robust["nominal"])
    single = max(_pct(_worst_row(robust, SENSOR_KINDS[k][0])) for k in ABRUPT_SINGLE)
    pair = _pct(_worst_row(robust, SENSOR_KINDS["two open (190 pairs)"][0]))
    target = float(robust["1 open @5h"]["paper_pct"])
    side = "above" if nominal > target else "at or below"
    within = ("every single abrupt fault within the paper's row" if single <= target else
              f"the worst single abrupt fault {single - target:.1f} points above the "
              "paper's row")
    lines += ["", f"A single abrupt fault costs `robust` at most {single - nominal:.1f} points "
              f"over its own fault-free worst under the same variability ({nominal:.1f} %, "
              f"itself {side} the paper's {target:g} %; {within}), a pair of open "
              f"thermocouples {pair - nominal:.1f}."]
    return "\n".join(lines)


def _missed(robust: dict, rows: list[str]) -> str:
    """Faulty thermocouples never flagged, of those in the rows."""
    missed = sum(int(robust[r]["tc_missed"]) for r in rows)
    total = sum(int(robust[r]["scenarios"]) for r in rows)
    return f"{missed} of {total} faulty thermocouples never flagged"


def _supervised(robust: dict, rows: list[str]) -> str:
    """What the supervisor did in the rows: the scenarios whose shares it had learnt
    anew, and those it latched in its safe mode."""
    total = sum(int(robust[r]["scenarios"]) for r in rows)
    relearnt = sum(int(robust[r]["relearnt"]) for r in rows)
    safe = sum(int(robust[r]["safe_modes"]) for r in rows)
    return (f"the supervisor had the shares learnt anew in {relearnt} of {total}, "
            f"latched its safe mode in {safe}")


def _drift_detection(robust: dict, rows: list[str]) -> str:
    """The drift rows' detection: missed, and the delays of the slowest and fastest."""
    missed = sum(int(robust[r]["tc_missed"]) for r in rows)
    spans = []
    for rate, names in DRIFT_ROWS.items():
        low = min(float(robust[r]["tc_delay_min_h"]) for r in names)
        high = max(float(robust[r]["tc_delay_max_h"]) for r in names)
        spans.append(f"{rate:g} K/h {low:.1f}-{high:.1f} h")
    return (f"{missed} missed; after the onset: " + ", ".join(spans)
            + " (relaxed blanket)")


def read_json(path: Path) -> dict:
    """A benchmark's kept figures (``--json``)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise SystemExit(_usage(f"cannot read {path}: {err}")) from None


_INTERRUPT_CASES = {"run.py": "`run.py` (4 s into a 3000 h run)",
                    "campaign.py": "`campaign.py` (a chunk running)"}


def interrupt_table(figures: dict) -> str:
    """Seconds from a signal to the end of each command, median and maximum."""
    lines = [f"Measured with `{figures['command']}`, from the signal to the end of the "
             "process:", "", "| command | SIGINT median / max | SIGTERM median / max |",
             "|---|---|---|"]
    for key, label in _INTERRUPT_CASES.items():
        cells = [f"{figures[key][sig]['median_s']:.3f} / {figures[key][sig]['max_s']:.3f} s"
                 for sig in ("SIGINT", "SIGTERM")]
        lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


def interrupt_summary(figures: dict) -> str:
    """The benchmark's one line for docs/benchmarks.md."""
    worst = max(figures[k][s]["max_s"] for k in _INTERRUPT_CASES for s in ("SIGINT", "SIGTERM"))
    tries = sum(figures[k][s]["tries"] for k in _INTERRUPT_CASES for s in ("SIGINT", "SIGTERM"))
    return (f"- `python benchmarks/bench_interrupt.py [--tries 5] [--json FILE]`: seconds from "
            "SIGINT or\n  SIGTERM to the end of `run.py` and `campaign.py` (at most "
            f"{worst:.3f} s in {tries} tries;\n  docs/reliability.md).")


def blocks() -> dict[str, Callable[[], str]]:
    """Each generated block by name, as a function of the committed result files."""
    def t1():
        return (read_table(CAMPAIGN / "table1-paper.csv"),
                read_table(CAMPAIGN / "table1-robust.csv"),
                read_table(CAMPAIGN / "table1-robust-no-isolation.csv"))

    def sensors():
        return (read_table(CAMPAIGN / "sensors" / "table1-paper.csv"),
                read_table(CAMPAIGN / "sensors" / "table1-robust.csv"))

    def interrupt():
        return read_json(BENCHMARKS / "interrupt.json")

    return {"table1-readme": lambda: table1_readme(*t1()),
            "interrupt-reliability": lambda: interrupt_table(interrupt()),
            "interrupt-benchmarks": lambda: interrupt_summary(interrupt()),
            "table1-results": lambda: table1_results(*t1()),
            "sensors-readme": lambda: sensors_readme(*sensors()),
            **bench_numbers.blocks(BENCHMARKS)}


#: The pages that carry generated blocks.
PAGES = (REPO / "README.md", REPO / "docs" / "results.md", REPO / "docs" / "reliability.md",
         REPO / "docs" / "benchmarks.md")


def _marked(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- numbers:{re.escape(name)} -->\n)(.*?)(\n<!-- /numbers:"
                      rf"{re.escape(name)} -->)", re.S)


def regenerate(text: str, made: dict[str, str]) -> str:
    """``text`` with every generated block it holds replaced by its current content."""
    for name, content in made.items():
        text = _marked(name).sub(lambda m, c=content: m[1] + c + m[3], text)
    return text


def main(argv=None) -> int:
    """Rewrite (or with ``--check`` compare) the generated blocks of every page."""
    parser = argparse.ArgumentParser(
        prog="python -m orchestration.case.docs_numbers",
        description="Write the numbers the README and docs quote from the committed "
                    "result files (docs/campaign/), between <!-- numbers:NAME --> markers.",
        epilog="exit status: 0 written or up to date, 1 --check found a difference, "
               "2 bad arguments or a missing source")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 naming each page and block that differs")
    args = parser.parse_args(argv)
    made = {name: make() for name, make in blocks().items()}
    found, stale = set(), []
    for page in PAGES:
        text = page.read_text()
        found |= {name for name in made if _marked(name).search(text)}
        new = regenerate(text, made)
        if new != text:
            stale.append(page)
            if not args.check:
                page.write_text(new)
    missing = sorted(set(made) - found)
    if missing:
        return _usage(f"no page carries the block(s) {', '.join(missing)}")
    if args.check and stale:
        print("docs_numbers: differs from the result files: "
              + ", ".join(str(p.relative_to(REPO)) for p in stale)
              + " (run python -m orchestration.case.docs_numbers)", file=sys.stderr)
        return EXIT_DIFFERS
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
