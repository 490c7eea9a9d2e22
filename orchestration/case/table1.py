"""The paper's Table 1 as single nominal runs through the FMUs, beside the paper's numbers.

    python -m orchestration.case.table1        # writes docs/table1.md and docs/table1.csv

Each row of the paper's Table 1 is run once with the nominal parameters (no
component variability), with the paper's controller (K = 50 I K/mm, 2 K band)
and with the default ``robust`` controller (with the isolation contactors; the
stuck-relay rows also without them). The paper does not say which zones it
failed; the rows use the zones where a fault hurts most in this model: lower
mid-span zones for failed heaters and air gaps (they carry the largest
losses), upper mid-span zones for stuck-on heaters. "Two heaters stuck" is
read both ways (both closed; one closed, one open). The brute-force campaign
over all combinations with variability is separate.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from orchestration.case.baseline import uncontrolled_baseline
from orchestration.case.study import RunConfig, cosimulate, summarise
from orchestration.cosim.master import SimulationError
from orchestration.interop.fmus import REPO_ROOT, ensure_built
from turbineshell.core.units import COOLDOWN_S
from turbineshell.faults import parse_faults

#: (paper's case, faults here, the paper's peak-to-peak [%], the paper's mitigation)
CASES = (
    ("One to four failed heaters (1)", ["failed:15"], 22, "None required"),
    ("One to four failed heaters (2)", ["failed:15,16"], 22, "None required"),
    ("One to four failed heaters (3)", ["failed:14,15,16"], 22, "None required"),
    ("One to four failed heaters (4)", ["failed:14,15,16,17"], 22, "None required"),
    ("Five failed heaters", ["failed:13,14,15,16,17"], 29, "None required"),
    ("One heater stuck On", ["stuck_on:5"], 22, "None required"),
    ("Two heaters stuck (both closed)", ["stuck_on:5,6"], 30, "Maintenance procedure"),
    ("Two heaters stuck (one closed, one open)", ["stuck_on:5", "stuck_off:6"], 30,
     "Maintenance procedure"),
    ("Out-of-spec air gaps (2)", ["airgap:15,16"], 14, "None required"),
    ("6x heat losses - lower shell", ["loss_lower:6"], 34, "None required"),
    ("7x heat losses - lower shell", ["loss_lower:7"], 68, "Implement insulation specification"),
)
COLUMNS = ("case", "faults", "controller", "paper_peak_to_peak_pct", "peak_to_peak_pct",
           "peak_to_peak_mm", "mid_span_max_pct", "reduction_vs_uncontrolled_pct",
           "relay_operations_total", "relay_operations_per_zone_per_day_max",
           "heater_energy_kWh", "max_blanket_temperature_degC")
#: (label, controller name, isolation contactors) of the table's columns
CONTROLLERS = (("paper", "paper", True), ("robust", "robust", True),
               ("robust, no isolation", "robust", False))


def run_table(log=print) -> list[dict]:
    """Co-simulate every Table 1 case through the FMUs for each controller."""
    fmus = ensure_built()
    base = uncontrolled_baseline(60.0, COOLDOWN_S)
    peak, ppk_unc = base.peak_m, base.ppk_m
    rows = []
    for (case, specs, paper, _), (label, name, isolation) in (
            (c, k) for c in (("Nominal (no faults)", [], None, ""), *CASES)
            for k in CONTROLLERS if k[2] or "stuck" in c[0]):
        config = RunConfig(faults=parse_faults(specs), controller_name=name,
                           isolation=isolation)
        row = {"case": case, "faults": " ".join(specs) or "none", "controller": label,
               "paper_peak_to_peak_pct": paper}
        try:
            metrics = summarise(cosimulate(fmus, config), config, peak, ppk_unc)
        except SimulationError as exc:  # e.g. a shell beyond the FMUs' 1500 K input range
            rows.append(row | {k: None for k in COLUMNS[4:]} | {"refused": str(exc)})
            if log:
                log(f"{case:40s} {row['faults']:24s} {label:21s} paper {paper!s:>4} %   "
                    f"REFUSED: {str(exc).splitlines()[0]}")
            continue
        row |= {k: metrics[k] for k in COLUMNS[4:]}
        rows.append(row)
        if log:
            log(f"{case:40s} {row['faults']:24s} {label:21s} paper {paper!s:>4} %   "
                f"{row['peak_to_peak_pct']:7.1f} %")
    return rows


def write(rows: list[dict], out_dir: Path) -> None:
    """Write docs/table1.md and docs/table1.csv."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "table1.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "Single nominal runs through the FMUs (`python -m orchestration.case.table1`).",
        "",
        "| case (paper's Table 1) | faults here | controller | paper: peak-to-peak % | "
        "here: peak-to-peak % (mm) | here: max hog % | relay operations | worst zone "
        "ops/day | heater energy kWh | hottest blanket °C |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = "—" if r["paper_peak_to_peak_pct"] is None else f"{r['paper_peak_to_peak_pct']}"
        if "refused" in r:
            reason = r["refused"].splitlines()
            lines.append(f"| {r['case']} | `{r['faults']}` | {r['controller']} | {paper} | "
                         f"not run to the end: {reason[0]} {reason[-1].strip()} | | | | | |")
            continue
        lines.append(
            f"| {r['case']} | `{r['faults']}` | {r['controller']} | {paper} | "
            f"{r['peak_to_peak_pct']:.1f} ({r['peak_to_peak_mm']:.3f}) | "
            f"{r['mid_span_max_pct']:.1f} | {r['relay_operations_total']} | "
            f"{r['relay_operations_per_zone_per_day_max']:.0f} | "
            f"{r['heater_energy_kWh']:.0f} | {r['max_blanket_temperature_degC']:.0f} |")
    (out_dir / "table1.md").write_text("\n".join(lines) + "\n")


def main() -> int:
    """Command-line entry point: regenerate Table 1 through the FMUs."""
    write(run_table(), REPO_ROOT / "docs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
