"""Figures and tables of a campaign's SQLite results (the paper's Figure 8 and Table 1).

    python -m orchestration.campaign report results/campaign-paper-robust
    python -m orchestration.campaign compare results/campaign-paper-paper \
        results/campaign-paper-robust
"""

from __future__ import annotations

import csv
import json
import sqlite3
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import gaussian_kde  # noqa: E402

TABLE_COLUMNS = ("row", "scenarios", "paper_pct", "worst_pct", "p99_pct", "p95_pct",
                 "median_pct", "worst_faults", "worst_draw", "max_blanket_degC",
                 "max_relay_ops_zone", "median_relay_ops", "max_relay_ops_zone_per_day",
                 "median_heater_energy_kWh", "false_alarms", "median_detection_h")
#: Added for campaigns with thermocouple rows (kinds ``tc_*`` and ``nominal``): faulty
#: thermocouples not flagged, healthy ones flagged, and the first detection of a faulty
#: one after the row's onset (min and max over the row) [h].
SENSOR_COLUMNS = ("tc_missed", "tc_false_alarms", "tc_delay_min_h", "tc_delay_max_h")


def load(folder: Path) -> tuple[dict, dict[str, np.ndarray], list[dict]]:
    """Definition, peak-to-peak values by row, and the worst scenario of every row."""
    db = sqlite3.connect(Path(folder) / "campaign.sqlite")
    try:
        definition = json.loads(db.execute(
            "SELECT value FROM meta WHERE key = 'definition'").fetchone()[0])
        values, worst = {}, []
        for row in definition["rows"]:
            name = row["name"]
            data = np.array([r[0] for r in db.execute(
                "SELECT peak_to_peak_pct FROM scenarios WHERE row = ? ORDER BY combo, draw",
                (name,))])
            if data.size == 0:
                continue
            values[name] = data
            w = db.execute(
                "SELECT faults, draw, peak_to_peak_pct FROM scenarios WHERE row = ? "
                "ORDER BY peak_to_peak_pct DESC LIMIT 1", (name,)).fetchone()
            extra = db.execute(
                "SELECT MAX(blanket_max_degC), MAX(relay_ops_max_zone), SUM(false_alarms) "
                "FROM scenarios WHERE row = ?", (name,)).fetchone()
            ops, energy, detection = (np.array([r[0] for r in db.execute(
                f"SELECT {col} FROM scenarios WHERE row = ?", (name,))], dtype=float)
                for col in ("relay_ops_total", "heater_energy_kWh", "first_detection_h"))
            worst.append({"row": name, "paper_pct": row.get("paper_pct"), "faults": w[0],
                          "draw": w[1], "blanket": extra[0], "ops": extra[1],
                          "false_alarms": extra[2], "median_ops": float(np.median(ops)),
                          "median_energy": float(np.median(energy)),
                          "median_detection": float(np.nanmedian(detection))
                          if np.isfinite(detection).any() else None,
                          **_sensor_summary(db, name, row.get("onset_s", 0.0))})
        definition["duration_days"] = definition["duration_s"] / 86400.0
        return definition, values, worst
    finally:
        db.close()


def _sensor_summary(db, name: str, onset_s: float) -> dict:
    """The thermocouple columns of a row (None where the store predates them)."""
    missed, false, first, last = db.execute(
        "SELECT SUM(tc_missed), SUM(tc_false_alarms), MIN(tc_first_detection_h), "
        "MAX(tc_first_detection_h) FROM scenarios WHERE row = ?", (name,)).fetchone()
    onset_h = onset_s / 3600.0
    return {"tc_missed": missed, "tc_false_alarms": false,
            "tc_delay_min_h": None if first is None else first - onset_h,
            "tc_delay_max_h": None if last is None else last - onset_h}


def has_sensor_rows(definition: dict) -> bool:
    """Whether a campaign has thermocouple or nominal rows (its tables then show the
    thermocouple columns)."""
    from turbineshell.scenarios import NOMINAL_KIND, SENSOR_ROW_KINDS

    return any(r["kind"] in (*SENSOR_ROW_KINDS, NOMINAL_KIND) for r in definition["rows"])


def table(values: dict[str, np.ndarray], worst: list[dict], days: float = 12.5
          ) -> list[dict]:
    """Table 1 rows: worst and percentile peak-to-peak, relay operations, energy, alarms."""
    rows = []
    for w in worst:
        v = values[w["row"]]
        rows.append({
            "row": w["row"], "scenarios": int(v.size), "paper_pct": w["paper_pct"],
            "worst_pct": float(v.max()), "p99_pct": float(np.percentile(v, 99)),
            "p95_pct": float(np.percentile(v, 95)), "median_pct": float(np.median(v)),
            "worst_faults": w["faults"], "worst_draw": w["draw"],
            "max_blanket_degC": float(w["blanket"]), "max_relay_ops_zone": int(w["ops"]),
            "median_relay_ops": w["median_ops"],
            "max_relay_ops_zone_per_day": float(w["ops"]) / days,
            "median_heater_energy_kWh": w["median_energy"],
            "false_alarms": int(w["false_alarms"] or 0),
            "median_detection_h": w["median_detection"],
            **{c: w.get(c) for c in SENSOR_COLUMNS},
        })
    return rows


def figure8(values: dict[str, np.ndarray], path: Path, title: str) -> Path | None:
    """PDF estimates of peak-to-peak deflection for 1, 2, 3 and 4 failed heaters."""
    names = [n for n in ("1 failed", "2 failed", "3 failed", "4 failed") if n in values]
    if not names:
        return None
    fig, axes = plt.subplots(2, 2, figsize=(7.0, 5.6), constrained_layout=True)
    for ax, name in zip(axes.ravel(), names, strict=False):
        v = values[name]
        grid = np.linspace(max(0.0, v.min() - 0.1 * np.ptp(v) - 1.0),
                           v.max() + 0.1 * np.ptp(v) + 1.0, 400)
        if v.size > 1 and np.ptp(v) > 0:
            ax.plot(grid, gaussian_kde(v)(grid), color="0.1")
        ax.hist(v, bins=min(40, max(5, v.size // 10)), density=True, color="0.8")
        ax.axvline(v.max(), color="0.4", ls="--", lw=0.8)
        ax.set_title(f"{name}: {v.size} scenarios, worst {v.max():.0f} %", fontsize=9)
        ax.set_xlabel("mid-span peak-to-peak [% of uncontrolled peak]", fontsize=8)
        ax.set_ylabel("probability density [1/%]", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def report(folder: Path) -> list[Path]:
    """Write figure8.png, table1.md and table1.csv into ``folder``; return their paths."""
    folder = Path(folder)
    definition, values, worst = load(folder)
    rows = table(values, worst, definition["duration_days"])
    out = []
    label = _controller_label(definition)
    fig = figure8(values, folder / "figure8.png",
                  f"Campaign {definition['name']!r}, {label}: failed heaters under "
                  "component variability")
    if fig:
        out.append(fig)
    sensors = has_sensor_rows(definition)
    columns = TABLE_COLUMNS + (SENSOR_COLUMNS if sensors else ())
    with open(folder / "table1.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    out.append(folder / "table1.csv")
    extra_head = (" thermocouples missed | thermocouple false alarms | detected after "
                  "the onset [h] |") if sensors else ""
    lines = [f"Controller: {label}.", "",
             "| case | scenarios | paper % | worst % | 99th pct % | 95th pct % | median % "
             "| worst scenario (draw) | median relay ops | worst zone ops/day | median kWh "
             "| hottest blanket °C | false alarms |" + extra_head,
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
             + ("---|---|---|" if sensors else "")]
    for r in rows:
        paper = "—" if r["paper_pct"] is None else f"{r['paper_pct']:g}"
        lines.append(f"| {r['row']} | {r['scenarios']} | {paper} | {r['worst_pct']:.1f} | "
                     f"{r['p99_pct']:.1f} | {r['p95_pct']:.1f} | {r['median_pct']:.1f} | "
                     f"`{r['worst_faults']}` ({r['worst_draw']}) | {r['median_relay_ops']:.0f} "
                     f"| {r['max_relay_ops_zone_per_day']:.0f} | "
                     f"{r['median_heater_energy_kWh']:.0f} | {r['max_blanket_degC']:.0f} | "
                     f"{r['false_alarms']} |" + (_sensor_cells(r) if sensors else ""))
    (folder / "table1.md").write_text("\n".join(lines) + "\n")
    out.append(folder / "table1.md")
    return out


def _sensor_cells(r: dict) -> str:
    """The thermocouple cells of a Table 1 row: missed, false alarms, detection delay."""
    low, high = r["tc_delay_min_h"], r["tc_delay_max_h"]
    delay = "—" if low is None else (f"{low:.2f}" if abs(high - low) < 5e-3
                                     else f"{low:.2f}–{high:.2f}")
    return f" {r['tc_missed']} | {r['tc_false_alarms']} | {delay} |"


def _controller_label(definition: dict) -> str:
    name = definition.get("controller", "paper")
    isolation = definition.get("isolation", False) and name == "robust"
    return f"`{name}`" + (", isolation contactors" if isolation else
                          (", no isolation contactors" if name == "robust" else ""))


def compare(folders: list[Path], out_dir: Path) -> list[Path]:
    """Table 1 of several campaigns side by side (worst case and median per row, relay
    operations) and Figure 8 with one PDF per campaign; ``compare.md`` and
    ``figure8_compare.png`` in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loaded = []
    for folder in folders:
        definition, values, worst = load(folder)
        loaded.append((_controller_label(definition), values,
                       {r["row"]: r for r in table(values, worst, definition["duration_days"])}))
    names = list(dict.fromkeys(n for _, _, rows in loaded for n in rows))
    head = "| case | paper % | " + " | ".join(
        f"{label} worst % | median % | median relay ops" for label, _, _ in loaded) + " |"
    lines = [head, "|---|---|" + "---|---|---|" * len(loaded)]
    for name in names:
        cells = []
        paper = None
        for _, _, rows in loaded:
            r = rows.get(name)
            if r is None:
                cells.append("— | — | —")
                continue
            paper = r["paper_pct"] if paper is None else paper
            cells.append(f"{r['worst_pct']:.1f} | {r['median_pct']:.1f} | "
                         f"{r['median_relay_ops']:.0f}")
        paper_text = "—" if paper is None else f"{paper:g}"
        lines.append(f"| {name} | {paper_text} | " + " | ".join(cells) + " |")
    (out_dir / "compare.md").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(2, 2, figsize=(7.0, 5.6), constrained_layout=True)
    styles = ("0.1", "tab:red", "tab:blue")
    for ax, name in zip(axes.ravel(), ("1 failed", "2 failed", "3 failed", "4 failed"),
                        strict=True):
        for (label, values, _), color in zip(loaded, styles, strict=False):
            v = values.get(name)
            if v is None or v.size < 2 or np.ptp(v) == 0:
                continue
            grid = np.linspace(0.0, v.max() * 1.1 + 1.0, 400)
            ax.plot(grid, gaussian_kde(v)(grid), color=color,
                    label=f"{label.replace('`', '')}: worst {v.max():.0f} %")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("mid-span peak-to-peak [% of uncontrolled peak]", fontsize=8)
        ax.set_ylabel("probability density [1/%]", fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle("Figure 8: failed heaters under component variability, by controller",
                 fontsize=10)
    fig.savefig(out_dir / "figure8_compare.png", dpi=110)
    plt.close(fig)
    return [out_dir / "compare.md", out_dir / "figure8_compare.png"]
