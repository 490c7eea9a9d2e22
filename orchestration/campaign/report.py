"""Figures and tables of a campaign's SQLite results (the paper's Figure 8 and Table 1).

    python -m orchestration.campaign report results/campaign-paper-robust
    python -m orchestration.campaign compare results/campaign-paper-paper \
        results/campaign-paper-robust

The report knows each row's planned number of scenarios (from the stored definition).
A store that holds fewer (a campaign killed or still running) is still reported, from
the scenarios stored, but every such row says so: ``10 of 190 (partial)`` in the
scenarios cell of ``table1.md`` (``0 of 190 (not run)`` for a row with none, its
numbers ``—``) under a note naming the rows, ``scenarios`` and ``planned`` columns in
``table1.csv``, ``partial, 10 of 190`` in the figure's panel title, and
``(partial: 10 of 190)`` after the worst case in ``compare.md``. The command line
then prints a one-line warning naming those rows and exits with status 5
(:data:`orchestration.campaign.cli.EXIT_INCOMPLETE`; 0 when every row is complete).

Every file is written atomically (a temporary file in the same folder, renamed over
the old one: :func:`turbineshell.files.replaced_atomically`), only once all of them
are computed (the figure rendered in memory), and all or none: the temporaries are
renamed only once every one is written, so a failure leaves the previous files whole
and no temporary.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from dataclasses import dataclass, fields
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import gaussian_kde  # noqa: E402

from orchestration.campaign.definition import CampaignError  # noqa: E402
from turbineshell.core.units import COOLDOWN_S, hours, per_day  # noqa: E402
from turbineshell.files import replaced_atomically  # noqa: E402

#: ``scenarios``: stored in the folder's campaign.sqlite; ``planned``: the row's
#: combinations times draws (they differ only in an incomplete store). The other
#: columns are statistics over the row's scenarios of the store's metrics, named
#: ``<statistic>_<metric>`` after the metric's one name
#: (:data:`turbineshell.core.results.REPORTED_METRICS`): ``worst``, ``p99``, ``p95`` and
#: ``median`` of the peak-to-peak [%], the ``median`` relay operations, heater energy
#: and first detection; a metric that is itself a maximum is named as it is for its
#: maximum over the row (``max_blanket_temperature_degC``, ``relay_operations_max_zone``
#: and its rate ``relay_operations_per_zone_per_day_max``), and ``false_alarms`` is
#: the row's sum.
TABLE_COLUMNS = ("row", "scenarios", "planned", "paper_pct", "worst_pct", "p99_pct", "p95_pct",
                 "median_pct", "worst_faults", "worst_draw", "max_abs_deflection_pct",
                 "max_abs_deflection_mm", "max_blanket_temperature_degC",
                 "relay_operations_max_zone", "median_relay_operations_total",
                 "relay_operations_per_zone_per_day_max", "median_heater_energy_kWh",
                 "false_alarms", "median_first_detection_h")
#: Added for campaigns with thermocouple rows (kinds ``tc_*`` and ``nominal``): faulty
#: thermocouples not flagged, healthy ones flagged, and the first detection of a faulty
#: one after the row's onset (min and max over the row) [h]; the scenarios in which the
#: supervisor had the relaxed shares learnt anew, and in which it latched its safe mode.
SENSOR_COLUMNS = ("tc_missed", "tc_false_alarms", "tc_delay_min_h", "tc_delay_max_h",
                  "relearnt", "safe_modes")


@dataclass(frozen=True)
class Shortfall:
    """A row of a report whose store holds fewer scenarios than the row plans."""

    row: str
    stored: int
    planned: int
    folder: Path

    def __str__(self) -> str:
        return f"{self.row!r} {self.stored} of {self.planned}"


@dataclass(frozen=True)
class Report:
    """The files a report wrote and the rows it found incomplete (none: complete)."""

    paths: list[Path]
    incomplete: list[Shortfall]

    @property
    def complete(self) -> bool:
        """Whether every row of every store had all its planned scenarios."""
        return not self.incomplete


def planned_scenarios(definition: dict) -> dict[str, int]:
    """Each row's planned number of scenarios (combinations x draws), from a stored
    definition, counted (never enumerated)."""
    from turbineshell.scenarios import StudyRow

    names = {f.name for f in fields(StudyRow)}
    return {row["name"]: StudyRow(**{k: v for k, v in row.items() if k in names}).n_scenarios
            for row in definition["rows"]}


def load(folder: Path) -> tuple[dict, dict[str, np.ndarray], list[dict]]:
    """Definition, peak-to-peak values by row (rows with scenarios stored), and a summary
    of every row of the definition: its worst scenario and the other Table 1 numbers,
    ``stored`` and ``planned`` (only those two for a row with nothing stored). The store
    is opened as a run opens it (:class:`~orchestration.campaign.store.Store`), so one
    written with older column names is read under the current ones."""
    from orchestration.campaign.store import Store

    db = Store(Path(folder) / "campaign.sqlite").db
    try:
        definition = json.loads(db.execute(
            "SELECT value FROM meta WHERE key = 'definition'").fetchone()[0])
        planned = planned_scenarios(definition)
        values, worst = {}, []
        for row in definition["rows"]:
            name = row["name"]
            data = np.array([r[0] for r in db.execute(
                "SELECT peak_to_peak_pct FROM scenarios WHERE row = ? ORDER BY combo, draw",
                (name,))])
            counts = {"row": name, "paper_pct": row.get("paper_pct"), "stored": int(data.size),
                      "planned": planned[name]}
            if data.size == 0:
                worst.append(counts)
                continue
            values[name] = data
            w = db.execute(
                "SELECT faults, draw, peak_to_peak_pct FROM scenarios WHERE row = ? "
                "ORDER BY peak_to_peak_pct DESC LIMIT 1", (name,)).fetchone()
            extra = db.execute(
                "SELECT MAX(max_blanket_temperature_degC), MAX(relay_operations_max_zone), "
                "SUM(false_alarms), MAX(max_abs_deflection_pct), MAX(max_abs_deflection_mm) "
                "FROM scenarios WHERE row = ?", (name,)).fetchone()
            ops, energy, detection = (np.array([r[0] for r in db.execute(
                f"SELECT {col} FROM scenarios WHERE row = ?", (name,))], dtype=float)
                for col in ("relay_operations_total", "heater_energy_kWh",
                            "first_detection_h"))
            worst.append({**counts, "faults": w[0], "draw": w[1],
                          "max_blanket_temperature_degC": extra[0],
                          "relay_operations_max_zone": extra[1], "false_alarms": extra[2],
                          "max_abs_deflection_pct": extra[3],
                          "max_abs_deflection_mm": extra[4],
                          "median_relay_operations_total": float(np.median(ops)),
                          "median_heater_energy_kWh": float(np.median(energy)),
                          "median_first_detection_h": float(np.nanmedian(detection))
                          if np.isfinite(detection).any() else None,
                          **_sensor_summary(db, name, row.get("onset_s", 0.0))})
        return definition, values, worst
    finally:
        db.close()


def _sensor_summary(db, name: str, onset_s: float) -> dict:
    """The thermocouple columns of a row (None where the store predates them)."""
    missed, false, first, last, relearnt, safe = db.execute(
        "SELECT SUM(tc_missed), SUM(tc_false_alarms), MIN(tc_first_detection_h), "
        "MAX(tc_first_detection_h), COUNT(shares_relearnt_h), COUNT(safe_mode_h) "
        "FROM scenarios WHERE row = ?", (name,)).fetchone()
    onset_h = hours(onset_s)
    return {"tc_missed": missed, "tc_false_alarms": false,
            "tc_delay_min_h": None if first is None else first - onset_h,
            "tc_delay_max_h": None if last is None else last - onset_h,
            "relearnt": relearnt, "safe_modes": safe}


def has_sensor_rows(definition: dict) -> bool:
    """Whether a campaign has thermocouple or nominal rows (its tables then show the
    thermocouple columns)."""
    from turbineshell.scenarios import (
        MIXED_PAIR_KINDS,
        NOMINAL_KIND,
        SECOND_ROW_KINDS,
        SENSOR_ROW_KINDS,
    )

    kinds = (*SENSOR_ROW_KINDS, *MIXED_PAIR_KINDS, *SECOND_ROW_KINDS, NOMINAL_KIND)
    return any(r["kind"] in kinds for r in definition["rows"])


def table(values: dict[str, np.ndarray], worst: list[dict], duration_s: float = COOLDOWN_S
          ) -> list[dict]:
    """Table 1 rows: worst and percentile peak-to-peak, relay operations, energy, alarms;
    ``scenarios`` stored of ``planned`` (a row with none stored: its numbers None). The
    busiest zone's relay operations per day over the campaign's ``duration_s`` [s]."""
    rows = []
    for w in worst:
        if w["row"] not in values:
            rows.append({c: None for c in TABLE_COLUMNS + SENSOR_COLUMNS} | {
                "row": w["row"], "scenarios": 0, "planned": w["planned"],
                "paper_pct": w["paper_pct"]})
            continue
        v = values[w["row"]]
        rows.append({
            "row": w["row"], "scenarios": int(v.size), "planned": w["planned"],
            "paper_pct": w["paper_pct"],
            "worst_pct": float(v.max()), "p99_pct": float(np.percentile(v, 99)),
            "p95_pct": float(np.percentile(v, 95)), "median_pct": float(np.median(v)),
            "worst_faults": w["faults"], "worst_draw": w["draw"],
            # the clearance is every station's: the largest |deflection| anywhere
            "max_abs_deflection_pct": float(w["max_abs_deflection_pct"]),
            "max_abs_deflection_mm": float(w["max_abs_deflection_mm"]),
            "max_blanket_temperature_degC": float(w["max_blanket_temperature_degC"]),
            "relay_operations_max_zone": int(w["relay_operations_max_zone"]),
            "median_relay_operations_total": w["median_relay_operations_total"],
            "relay_operations_per_zone_per_day_max": per_day(
                float(w["relay_operations_max_zone"]), duration_s),
            "median_heater_energy_kWh": w["median_heater_energy_kWh"],
            "false_alarms": int(w["false_alarms"] or 0),
            "median_first_detection_h": w["median_first_detection_h"],
            **{c: w.get(c) for c in SENSOR_COLUMNS},
        })
    return rows


FIGURE_ROWS = ("1 failed", "2 failed", "3 failed", "4 failed")


def figure8(values: dict[str, np.ndarray], path: Path, title: str,
            planned: dict[str, int] | None = None) -> Path | None:
    """PDF estimates of peak-to-peak deflection for 1, 2, 3 and 4 failed heaters, written
    atomically to ``path`` (None, nothing written: no such row has scenarios). With
    ``planned`` (scenarios by row), a panel whose row has fewer stored says ``partial,
    n of N`` in its title, and a planned row with none stored gets an empty panel saying
    ``not run``."""
    png = _figure8_png(values, title, planned)
    if png is None:
        return None
    _write_all({Path(path): png})
    return path


def _figure8_png(values: dict[str, np.ndarray], title: str,
                 planned: dict[str, int] | None = None) -> bytes | None:
    """:func:`figure8` as PNG bytes, in memory."""
    planned = planned or {}
    names = [n for n in FIGURE_ROWS if n in values or n in planned]
    if not any(n in values for n in names):
        return None
    fig, axes = plt.subplots(2, 2, figsize=(7.0, 5.6), constrained_layout=True)
    try:
        for ax, name in zip(axes.ravel(), names, strict=False):
            _panel(ax, name, values.get(name), planned.get(name))
        for ax in axes.ravel()[len(names):]:
            ax.axis("off")
        fig.suptitle(title, fontsize=10)
        return _png(fig)
    finally:
        plt.close(fig)


def _panel(ax, name: str, v: np.ndarray | None, planned: int | None) -> None:
    """One panel of Figure 8: the row's histogram and density, or a note (not run)."""
    if v is None:
        ax.set_title(f"{name}: not run (0 of {planned})", fontsize=9, color="tab:red")
        ax.axis("off")
        return
    grid = np.linspace(max(0.0, v.min() - 0.1 * np.ptp(v) - 1.0),
                       v.max() + 0.1 * np.ptp(v) + 1.0, 400)
    if v.size > 1 and np.ptp(v) > 0:
        ax.plot(grid, gaussian_kde(v)(grid), color="0.1")
    ax.hist(v, bins=min(40, max(5, v.size // 10)), density=True, color="0.8")
    ax.axvline(v.max(), color="0.4", ls="--", lw=0.8)
    if planned is not None and v.size < planned:
        ax.set_title(f"{name}: partial, {v.size} of {planned}, worst {v.max():.0f} %",
                     fontsize=9, color="tab:red")
    else:
        ax.set_title(f"{name}: {v.size} scenarios, worst {v.max():.0f} %", fontsize=9)
    ax.set_xlabel("mid-span peak-to-peak [% of uncontrolled peak]", fontsize=8)
    ax.set_ylabel("probability density [1/%]", fontsize=8)
    ax.grid(alpha=0.3)


def _png(fig) -> bytes:
    """``fig`` as PNG bytes."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    return buffer.getvalue()


def _write_all(files: dict[Path, bytes | str]) -> None:
    """Write every file atomically, and all or none: each goes to a temporary beside it
    (:func:`turbineshell.files.replaced_atomically`), and the temporaries are renamed
    over the old files only once every one is written; a failure removes them all and
    leaves the old files whole. Text is written as UTF-8, as given (no newline
    translation: the CSV keeps its ``\\r\\n``)."""
    with contextlib.ExitStack() as stack:
        for path, data in files.items():
            tmp = stack.enter_context(replaced_atomically(path))
            tmp.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))


def shortfalls(worst: list[dict], folder: Path) -> list[Shortfall]:
    """The rows of ``worst`` (:func:`load`) with fewer scenarios stored than planned."""
    return [Shortfall(w["row"], w["stored"], w["planned"], Path(folder)) for w in worst
            if w["stored"] < w["planned"]]


def describe(missing: list[Shortfall]) -> str:
    """The incomplete rows, by folder: ``folder: 'row' 10 of 190, ...; folder: ...``."""
    by_folder: dict[Path, list[str]] = {}
    for m in missing:
        by_folder.setdefault(m.folder, []).append(str(m))
    return "; ".join(f"{folder}: {', '.join(rows)}" for folder, rows in by_folder.items())


def report(folder: Path) -> Report:
    """Write figure8.png, table1.csv and table1.md into ``folder`` (each atomically, once
    all are computed); return their paths and the incomplete rows. A folder they cannot
    be written to raises :class:`CampaignError`."""
    folder = Path(folder)
    definition, values, worst = load(folder)
    rows = table(values, worst, definition["duration_s"])
    missing = shortfalls(worst, folder)
    label = _controller_label(definition)
    sensors = has_sensor_rows(definition)
    columns = TABLE_COLUMNS + (SENSOR_COLUMNS if sensors else ())
    sheet = io.StringIO(newline="")
    writer = csv.DictWriter(sheet, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    markdown = _markdown(rows, label, sensors, missing)
    title = (f"Campaign {definition['name']!r}, {label}: failed heaters under component "
             "variability" + ("\nincomplete store: its partial rows are marked" if missing
                              else ""))
    png = _figure8_png(values, title, planned_scenarios(definition))
    files = {} if png is None else {folder / "figure8.png": png}
    files |= {folder / "table1.csv": sheet.getvalue(), folder / "table1.md": markdown}
    try:
        _write_all(files)
    except OSError as err:
        raise CampaignError(f"cannot write the report into {folder}: "
                            f"{err.strerror or err}") from None
    return Report(list(files), missing)


def _markdown(rows: list[dict], label: str, sensors: bool, missing: list[Shortfall]) -> str:
    """Table 1 as Markdown: the controller, a note naming the incomplete rows, the table."""
    extra_head = (" thermocouples missed | thermocouple false alarms | detected after "
                  "the onset [h] | shares relearnt | safe modes |") if sensors else ""
    lines = [f"Controller: {label}.", ""]
    if missing:
        lines += [f"**Incomplete store**: {', '.join(map(str, missing))} scenarios stored; "
                  "those rows describe the stored scenarios only (run the campaign again "
                  "to complete it).", ""]
    lines += ["| case | scenarios | paper % | worst % | 99th pct % | 95th pct % | median % "
              "| worst scenario (draw) | largest deflection at a station % (mm) "
              "| median relay ops | worst zone ops/day | median kWh "
              "| hottest blanket °C | false alarms |" + extra_head,
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
              + ("---|---|---|---|---|" if sensors else "")]
    for r in rows:
        paper = "—" if r["paper_pct"] is None else f"{r['paper_pct']:g}"
        if r["scenarios"] == 0:
            lines.append(f"| {r['row']} | 0 of {r['planned']} (not run) | {paper} |"
                         + " — |" * (11 + (5 if sensors else 0)))
            continue
        count = str(r["scenarios"]) if r["scenarios"] >= r["planned"] else \
            f"{r['scenarios']} of {r['planned']} (partial)"
        lines.append(f"| {r['row']} | {count} | {paper} | {r['worst_pct']:.1f} | "
                     f"{r['p99_pct']:.1f} | {r['p95_pct']:.1f} | {r['median_pct']:.1f} | "
                     f"`{r['worst_faults']}` ({r['worst_draw']}) | "
                     f"{r['max_abs_deflection_pct']:.1f} ({r['max_abs_deflection_mm']:.3f}) | "
                     f"{r['median_relay_operations_total']:.0f} | "
                     f"{r['relay_operations_per_zone_per_day_max']:.0f} | "
                     f"{r['median_heater_energy_kWh']:.0f} | "
                     f"{r['max_blanket_temperature_degC']:.0f} | "
                     f"{r['false_alarms']} |" + (_sensor_cells(r) if sensors else ""))
    return "\n".join(lines) + "\n"


def _sensor_cells(r: dict) -> str:
    """The thermocouple cells of a Table 1 row: missed, false alarms, detection delay."""
    low, high = r["tc_delay_min_h"], r["tc_delay_max_h"]
    delay = "—" if low is None else (f"{low:.2f}" if abs(high - low) < 5e-3
                                     else f"{low:.2f}–{high:.2f}")
    return (f" {r['tc_missed']} | {r['tc_false_alarms']} | {delay} | {r['relearnt']} | "
            f"{r['safe_modes']} |")


def _controller_label(definition: dict) -> str:
    name = definition.get("controller", "paper")
    isolation = definition.get("isolation", False) and name == "robust"
    ends = ", end-cell thermocouples" if definition.get("end_cell_thermocouples") else ""
    ends += ", duplex thermocouples" if definition.get("duplex_thermocouples") else ""
    noise = definition.get("noise_K", 0.0), definition.get("resolution_K", 0.0)
    noisy = (f", thermocouple noise {noise[0]:g} K and resolution {noise[1]:g} K"
             if any(noise) else "")
    return f"`{name}`" + (", isolation contactors" if isolation else
                          (", no isolation contactors" if name == "robust" else "")) + ends \
        + noisy


def compare(folders: list[Path], out_dir: Path) -> Report:
    """Table 1 of several campaigns side by side (worst case and median per row, relay
    operations) and Figure 8 with one PDF per campaign; ``compare.md`` and
    ``figure8_compare.png`` in ``out_dir``, each written atomically. A row a store holds
    only part of is marked ``(partial: n of N)`` after its worst case (``not run`` with
    none) and its curve's legend says ``partial``; the returned report lists them."""
    out_dir = Path(out_dir)
    loaded, missing = [], []
    for folder in folders:
        definition, values, worst = load(folder)
        missing += shortfalls(worst, folder)
        loaded.append((_controller_label(definition), values,
                       {r["row"]: r for r in table(values, worst, definition["duration_s"])}))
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
            if r["scenarios"] == 0:
                cells.append(f"not run (0 of {r['planned']}) | — | —")
                continue
            partial = "" if r["scenarios"] >= r["planned"] else \
                f" (partial: {r['scenarios']} of {r['planned']})"
            cells.append(f"{r['worst_pct']:.1f}{partial} | {r['median_pct']:.1f} | "
                         f"{r['median_relay_operations_total']:.0f}")
        paper_text = "—" if paper is None else f"{paper:g}"
        lines.append(f"| {name} | {paper_text} | " + " | ".join(cells) + " |")
    if missing:
        lines = [f"**Incomplete stores**: {describe(missing)} scenarios stored; those cells "
                 "describe the stored scenarios only.", "", *lines]
    fig, axes = plt.subplots(2, 2, figsize=(7.0, 5.6), constrained_layout=True)
    try:
        styles = ("0.1", "tab:red", "tab:blue")
        for ax, name in zip(axes.ravel(), FIGURE_ROWS, strict=True):
            for (label, values, rows), color in zip(loaded, styles, strict=False):
                v = values.get(name)
                if v is None or v.size < 2 or np.ptp(v) == 0:
                    continue
                planned = rows[name]["planned"]
                partial = "" if v.size >= planned else f", partial {v.size} of {planned}"
                grid = np.linspace(0.0, v.max() * 1.1 + 1.0, 400)
                ax.plot(grid, gaussian_kde(v)(grid), color=color,
                        label=f"{label.replace('`', '')}: worst {v.max():.0f} %{partial}")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("mid-span peak-to-peak [% of uncontrolled peak]", fontsize=8)
            ax.set_ylabel("probability density [1/%]", fontsize=8)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
        fig.suptitle("Figure 8: failed heaters under component variability, by controller"
                     + ("\nincomplete stores: partial curves are marked" if missing else ""),
                     fontsize=10)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            _write_all({out_dir / "compare.md": "\n".join(lines) + "\n",
                        out_dir / "figure8_compare.png": _png(fig)})
        except OSError as err:
            raise CampaignError(f"cannot write the comparison into {out_dir}: "
                                f"{err.strerror or err}") from None
    finally:
        plt.close(fig)
    return Report([out_dir / "compare.md", out_dir / "figure8_compare.png"], missing)
