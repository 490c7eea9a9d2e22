"""One-at-a-time sensitivity of the nominal uncontrolled cooldown, with a tornado figure.

    python -m orchestration.analysis.sensitivity [--out docs] [--preset d11]

writes ``sensitivity.csv``, ``sensitivity.md`` and ``fig_sensitivity_tornado.png``
into ``--out`` and prints the Markdown table.

The coefficients are exactly those that the robustness campaign varies
(:func:`turbineshell.scenarios.variability`): every heat-transfer
coefficient within ``1 +- HTC_SPREAD`` of nominal (blanket losses to ambient,
shell-to-rotor, upper-to-lower) and the blanket contact resistance within
``1 +- CONTACT_SPREAD``. Here each is moved alone to the two ends of its band,
uniformly over all zones for the per-zone factors, and the heaters-off cooldown
(300 h at 60 s steps) is measured with
:func:`orchestration.analysis.calibration.uncontrolled_metrics`: the mid-span
peak-to-peak in % of the run's own peak, the peak deflection and the time of
the largest mid-span hog (reverse-U).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from orchestration.analysis.calibration import CooldownMetrics, uncontrolled_metrics  # noqa: E402
from orchestration.interop.fmus import REPO_ROOT  # noqa: E402
from turbineshell.core import PlantConditions, preset  # noqa: E402
from turbineshell.core.units import COOLDOWN_S
from turbineshell.scenarios import CONTACT_SPREAD, HTC_SPREAD  # noqa: E402

DOCS = REPO_ROOT / "docs"
DURATION_S, DT_S = COOLDOWN_S, 60.0
CSV_NAME, MD_NAME, FIG_NAME = "sensitivity.csv", "sensitivity.md", "fig_sensitivity_tornado.png"
NOMINAL = "nominal (all factors 1)"
LOW_COLOUR, HIGH_COLOUR = "0.35", "0.75"
#: Peak-mm spreads within this fraction of the widest are reported as tied [-].
TIE = 0.05


@dataclass(frozen=True)
class Coefficient:
    """One coefficient of the campaign's variability, moved alone.

    Parameters
    ----------
    name : str
        Label in the table and the figure.
    field : str
        The :class:`~turbineshell.core.PlantConditions` multiplier it sets; a
        per-zone (tuple) field is set to the same factor in every zone.
    low, high : float
        The two ends of the campaign's band for it [-].
    """

    name: str
    field: str
    low: float
    high: float

    def conditions(self, factor: float, n_zones: int = 20) -> PlantConditions:
        """Nominal plant with this coefficient's multiplier set to ``factor`` [-]."""
        per_zone = isinstance(getattr(PlantConditions(n_zones=n_zones), self.field), tuple)
        value = (float(factor),) * n_zones if per_zone else float(factor)
        return PlantConditions(n_zones=n_zones, **{self.field: value})


#: The campaign's variability (scenarios.variability), one coefficient per factor it draws.
COEFFICIENTS = (
    Coefficient("blanket contact resistance", "contact_resistance_factor",
                1.0 - CONTACT_SPREAD, 1.0 + CONTACT_SPREAD),
    Coefficient("losses to ambient, all zones", "ambient_loss_factor",
                1.0 - HTC_SPREAD, 1.0 + HTC_SPREAD),
    Coefficient("shell-to-rotor conductance", "rotor_htc_factor",
                1.0 - HTC_SPREAD, 1.0 + HTC_SPREAD),
    Coefficient("upper-to-lower conductance", "interhalf_htc_factor",
                1.0 - HTC_SPREAD, 1.0 + HTC_SPREAD),
)


@dataclass(frozen=True)
class SensitivityRow:
    """One case of the study, in the units of the CSV columns.

    Attributes
    ----------
    coefficient : str
        Coefficient name, or :data:`NOMINAL` for the nominal plant.
    factor : float
        Its multiplier [-] (1 for the nominal row).
    peak_to_peak_pct : float
        Mid-span maximum minus minimum, in % of the run's own peak [%].
    peak_mm : float
        Peak |deflection| over all stations and times [mm].
    hog_time_h : float
        Time of the largest mid-span hog (reverse-U) [h] (NaN if none).
    d_peak_to_peak_pct_points, d_peak_mm, d_peak_rel_pct, d_hog_time_h : float
        Changes from nominal: percentage points, mm, % of the nominal peak, h.
    field : str
        The PlantConditions field that was set ("" for the nominal row).
    """

    coefficient: str
    factor: float
    peak_to_peak_pct: float
    peak_mm: float
    hog_time_h: float
    d_peak_to_peak_pct_points: float
    d_peak_mm: float
    d_peak_rel_pct: float
    d_hog_time_h: float
    field: str


COLUMNS = tuple(f.name for f in fields(SensitivityRow))


def case_metrics(params, profile, coefficient: Coefficient | None = None,
                 factor: float = 1.0) -> CooldownMetrics:
    """Metrics of the uncontrolled cooldown with one coefficient set to ``factor``.

    Parameters
    ----------
    params : ShellParameters
    profile : HotShutdownProfile
    coefficient : Coefficient or None
        The coefficient moved; None for the nominal plant (no conditions).
    factor : float
        Its multiplier [-].

    Returns
    -------
    CooldownMetrics
        Of the heaters-off cooldown, 300 h at 60 s steps.
    """
    conditions = None if coefficient is None else coefficient.conditions(factor, params.n_zones)
    return uncontrolled_metrics(params, profile, conditions, duration_s=DURATION_S, dt_s=DT_S)


def make_row(name: str, field: str, factor: float, m: CooldownMetrics,
             nominal: CooldownMetrics) -> SensitivityRow:
    """A table row of ``m``, with its changes from ``nominal``."""
    ppk, ppk0 = 100.0 * m.peak_to_peak, 100.0 * nominal.peak_to_peak
    peak, peak0 = 1e3 * m.peak_m, 1e3 * nominal.peak_m
    hog, hog0 = m.hog_time_s / 3600.0, nominal.hog_time_s / 3600.0
    return SensitivityRow(
        coefficient=name, factor=float(factor), peak_to_peak_pct=ppk, peak_mm=peak,
        hog_time_h=hog, d_peak_to_peak_pct_points=ppk - ppk0, d_peak_mm=peak - peak0,
        d_peak_rel_pct=100.0 * (peak - peak0) / peak0, d_hog_time_h=hog - hog0, field=field,
    )


def sensitivity_table(params, profile, coefficients=COEFFICIENTS) -> list[SensitivityRow]:
    """The nominal row, then each coefficient at its low and its high factor.

    Parameters
    ----------
    params : ShellParameters
    profile : HotShutdownProfile
    coefficients : sequence of Coefficient
        Coefficients to move, one at a time (default: the campaign's).

    Returns
    -------
    list of SensitivityRow
        ``1 + 2 * len(coefficients)`` rows, the nominal one first.
    """
    nominal = case_metrics(params, profile)
    rows = [make_row(NOMINAL, "", 1.0, nominal, nominal)]
    for c in coefficients:
        for factor in (c.low, c.high):
            rows.append(make_row(c.name, c.field, factor,
                                 case_metrics(params, profile, c, factor), nominal))
    return rows


def write_csv(rows, path: Path) -> Path:
    """Write the rows to ``path`` with the :data:`COLUMNS` header (full precision)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(asdict(r) for r in rows)
    return path


def _signed(value: float, digits: int) -> str:
    return "—" if math.isnan(value) else f"{value:+.{digits}f}"


def _plain(value: float, digits: int) -> str:
    return "—" if math.isnan(value) else f"{value:.{digits}f}"


def markdown_table(rows) -> str:
    """The rows as a Markdown table (nominal row first, changes from nominal beside)."""
    lines = [
        "| coefficient | factor | peak-to-peak % (Δ points) | peak mm (Δ mm, Δ %) "
        "| peak hog at h (Δ h) |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        if r.coefficient == NOMINAL:
            lines.append(f"| **{r.coefficient}** | 1 | **{r.peak_to_peak_pct:.1f}** | "
                         f"**{r.peak_mm:.4f}** | **{_plain(r.hog_time_h, 1)}** |")
            continue
        lines.append(
            f"| {r.coefficient} | {r.factor:g} | {r.peak_to_peak_pct:.1f} "
            f"({_signed(r.d_peak_to_peak_pct_points, 1)}) | {r.peak_mm:.4f} "
            f"({_signed(r.d_peak_mm, 4)}, {_signed(r.d_peak_rel_pct, 1)} %) | "
            f"{_plain(r.hog_time_h, 1)} ({_signed(r.d_hog_time_h, 1)}) |")
    return "\n".join(lines) + "\n"


def split_rows(rows) -> tuple[SensitivityRow, list[tuple[SensitivityRow, SensitivityRow]]]:
    """The nominal row and ``(low, high)`` row pairs per coefficient, in table order."""
    nominal = next(r for r in rows if r.coefficient == NOMINAL)
    pairs: dict[str, list[SensitivityRow]] = {}
    for r in rows:
        if r.coefficient != NOMINAL:
            pairs.setdefault(r.coefficient, []).append(r)
    return nominal, [tuple(sorted(p, key=lambda r: r.factor)) for p in pairs.values()]


def tornado_order(rows) -> list[tuple[SensitivityRow, SensitivityRow]]:
    """``(low, high)`` pairs sorted by the width of their peak-mm bar, widest first."""
    _, pairs = split_rows(rows)
    width = lambda pair: max(r.peak_mm for r in pair) - min(r.peak_mm for r in pair)  # noqa: E731
    return sorted(pairs, key=width, reverse=True)


#: Panels of the figure: (row attribute, axis label, decimals of the end labels).
PANELS = (
    ("peak_to_peak_pct", "mid-span peak-to-peak [% of own peak]", 1),
    ("peak_mm", "peak deflection [mm]", 3),
    ("hog_time_h", "time of the peak hog [h]", 1),
)


def plot_tornado(rows, path: Path, preset_name: str) -> Path:
    """Three-panel tornado: bars from nominal to the low and the high factor's value.

    Parameters
    ----------
    rows : sequence of SensitivityRow
        As :func:`sensitivity_table` returns them.
    path : Path
        PNG to write (150 dpi).
    preset_name : str
        Named in the title.

    Returns
    -------
    Path
        ``path``.
    """
    nominal, pairs = split_rows(rows)[0], tornado_order(rows)
    y = list(range(len(pairs)))[::-1]  # widest peak-mm bar on top
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 1.4 + 0.75 * len(pairs)), sharey=True,
                             constrained_layout=True)
    for ax, (attr, label, digits) in zip(axes, PANELS, strict=True):
        x0 = getattr(nominal, attr)
        ends = [getattr(r, attr) for pair in pairs for r in pair]
        span = max(abs(v - x0) for v in ends) or 1.0
        for yi, pair in zip(y, pairs, strict=True):
            for r, colour, dy in ((pair[0], LOW_COLOUR, 0.18), (pair[1], HIGH_COLOUR, -0.18)):
                value = getattr(r, attr)
                ax.barh(yi + dy, value - x0, left=x0, height=0.34, color=colour,
                        edgecolor="0.1", linewidth=0.6)
                right = value >= x0
                ax.text(value + (0.04 if right else -0.04) * span, yi + dy,
                        f"×{r.factor:g}: {value:.{digits}f}", va="center", fontsize=7.5,
                        ha="left" if right else "right")
        ax.axvline(x0, color="k", linewidth=1.0)
        ax.set_xlim(x0 - 1.9 * span, x0 + 1.9 * span)
        ax.set_xlabel(label, fontsize=9)
        ax.set_title(f"nominal {x0:.{digits}f}", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(axis="x", color="0.9", linewidth=0.6)
        ax.set_axisbelow(True)
    axes[0].set_yticks(y, [pair[0].coefficient for pair in pairs], fontsize=9)
    axes[0].set_ylim(-0.7, len(pairs) - 0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, facecolor=c, edgecolor="0.1")
               for c in (LOW_COLOUR, HIGH_COLOUR)]
    fig.legend(handles, ["low factor", "high factor"], loc="outside lower center", ncol=2,
               fontsize=8, frameon=False)
    fig.suptitle(
        f"Uncontrolled cooldown, preset {preset_name}, one coefficient at a time "
        f"(nominal: peak {nominal.peak_mm:.3f} mm, mid-span peak-to-peak "
        f"{nominal.peak_to_peak_pct:.1f} %, peak hog at {nominal.hog_time_h:.1f} h)",
        fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def ranking(rows) -> str:
    """One sentence ranking the coefficients by the spread of the peak deflection."""
    nominal, pairs = split_rows(rows)[0], tornado_order(rows)
    parts = "; ".join(
        f"{low.coefficient}, spread {_width((low, high)):.4f} mm ({low.peak_mm:.4f} mm at "
        f"×{low.factor:g}, {high.peak_mm:.4f} mm at ×{high.factor:g})" for low, high in pairs)
    top = _width(pairs[0]) if pairs else 0.0
    tied = sum(_width(p) >= (1.0 - TIE) * top for p in pairs)
    note = (f" The first {tied} spreads lie within {100 * TIE:.0f} % of one another: their "
            "order is not significant." if tied > 1 else "")
    return (f"By the spread of the peak deflection (nominal {nominal.peak_mm:.3f} mm) the "
            f"coefficients rank: {parts}.{note}")


def _pair(rows, field: str) -> tuple[SensitivityRow, SensitivityRow] | None:
    _, pairs = split_rows(rows)
    return next((p for p in pairs if p[0].field == field), None)


def physics_reading(rows, params) -> str:
    """Physical reading of the campaign's four coefficients, with this run's numbers.

    The mechanisms were read off preset ``d11``; each sentence states a direction
    (which factor gives the larger peak, the later hog, ...) and the paragraph is
    only returned if every such direction holds in ``rows``, else a note says so.

    Parameters
    ----------
    rows : sequence of SensitivityRow
        As :func:`sensitivity_table` returns them for :data:`COEFFICIENTS`.
    params : ShellParameters
        The preset's parameters (heat capacities, conductances quoted).

    Returns
    -------
    str
        A paragraph of Markdown (empty if a coefficient of the campaign is missing).
    """
    contact, loss = _pair(rows, "contact_resistance_factor"), _pair(rows, "ambient_loss_factor")
    rotor, inter = _pair(rows, "rotor_htc_factor"), _pair(rows, "interhalf_htc_factor")
    if None in (contact, loss, rotor, inter):
        return ""
    holds = (
        rotor[0].peak_mm > rotor[1].peak_mm and rotor[0].hog_time_h > rotor[1].hog_time_h,
        loss[1].peak_mm > loss[0].peak_mm and loss[1].hog_time_h < loss[0].hog_time_h,
        contact[0].peak_mm > contact[1].peak_mm
        and contact[0].peak_to_peak_pct < contact[1].peak_to_peak_pct,
        inter[1].peak_mm < inter[0].peak_mm
        and _width(inter) < min(_width(p) for p in (contact, loss, rotor)),
    )
    if not all(holds):
        return ("*The physical reading written for this study no longer matches the numbers "
                "(a direction it states does not hold): read the table afresh.*")
    e = params.element_length_m
    cap_pct = 100.0 * params.mass_per_length_upper_kg_per_m / params.mass_per_length_lower_kg_per_m
    g_up = params.blanket_loss_upper_W_per_K
    g_lo = [g_up * f for f in (min(params.lower_loss_profile), max(params.lower_loss_profile))]
    f = lambda r: f"×{r.factor:g} gives {r.peak_mm:.3f} mm at {r.hog_time_h:.1f} h"  # noqa: E731
    return (
        "The peak is set by the hog (reverse-U) that follows the early sag: the rotor, which "
        "loses heat only through the shell, lags behind it, becomes hotter and feeds heat to both "
        "halves through equal conductances, and the upper half, with "
        f"{cap_pct:.0f} % of the lower half's heat capacity per metre, warms more. "
        "A weaker shell-to-rotor conductance keeps that heat in the rotor longer, so that it "
        f"arrives when the shell is colder: {f(rotor[0])}, {f(rotor[1])}. "
        "Larger losses to ambient cool the shell faster away from the rotor and give a larger, "
        f"earlier hog: {f(loss[1])}, {f(loss[0])}. "
        "The contact resistance changes the two halves' losses unequally: a lower blanket "
        f"loses {g_lo[0]:.1f} to {g_lo[1]:.1f} W/K against {g_up:.1f} W/K for an upper one, "
        f"so the {params.blanket_contact_conductance_W_per_K:.0f} W/K contact in series cuts "
        f"the lower losses proportionally more; a lower resistance (×{contact[0].factor:g}) "
        "makes the lower half cool relatively faster, which shrinks the early sag "
        f"(peak-to-peak {contact[0].peak_to_peak_pct:.1f} % against "
        f"{contact[1].peak_to_peak_pct:.1f} % at ×{contact[1].factor:g}) and enlarges the hog "
        f"({contact[0].peak_mm:.3f} against {contact[1].peak_mm:.3f} mm). "
        "The direct upper-to-lower conductance pulls the halves together, so the stronger one "
        f"gives the smaller peak, but it is small "
        f"({params.interhalf_conductance_W_per_m_K * e:.1f} W/K per element, against "
        f"{params.rotor_conductance_W_per_m_K * e:.1f} W/K from each half to the rotor) and "
        f"moves the peak least ({inter[0].peak_mm:.3f} to {inter[1].peak_mm:.3f} mm)."
    )


def _width(pair, attr: str = "peak_mm") -> float:
    return abs(getattr(pair[1], attr) - getattr(pair[0], attr))


PAGE = """\
# Sensitivity of the uncontrolled cooldown (preset `{preset}`)

*Generated by `python -m orchestration.analysis.sensitivity --out docs --preset {preset}`
(`orchestration/analysis/sensitivity.py`); do not edit by hand.*

The robustness campaign (`turbineshell.scenarios.variability`) draws every
heat-transfer coefficient uniformly within ±{htc:.0f} % of nominal (blanket losses to
ambient per zone, shell-to-rotor, upper-to-lower) and the blanket contact resistance
within ±{contact:.0f} % per zone. To see which of them the deflection depends on, each is
moved here *alone* to the two ends of its band, with the same factor in every zone for the
per-zone ones, and the nominal uncontrolled cooldown (heaters off, 300 h at 60 s steps) is
measured: the mid-span peak-to-peak in % of that run's own peak, the peak |deflection|
over all stations and times, and the time of the largest mid-span hog (reverse-U).
Axial conduction and the half-wide loss factors (`loss_lower_factor`,
`loss_upper_factor`) are fault or calibration knobs, not part of the campaign's
variability, and are not varied here. The data are in [`sensitivity.csv`](sensitivity.csv)
(changes from nominal in percentage points, mm, % of the nominal peak and h).

{table}
![Tornado: each metric when one coefficient is at the low or the high end of its
band, drawn from the nominal value]({figure})

## Reading

{ranking}

{physics}
"""


def write_page(rows, path: Path, preset_name: str, params, figure: str = FIG_NAME) -> Path:
    """The Markdown page: what is varied and why, the command, table, figure, reading."""
    text = PAGE.format(preset=preset_name, htc=100 * HTC_SPREAD, contact=100 * CONTACT_SPREAD,
                       table=markdown_table(rows), figure=figure, ranking=ranking(rows),
                       physics=physics_reading(rows, params))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.rstrip("\n") + "\n")
    return path


def main(argv=None) -> int:
    """Command-line entry point: the sensitivity study and its tornado figure."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.analysis.sensitivity",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DOCS, help="output folder (default: docs)")
    parser.add_argument("--preset", default="d11", help="plant preset (default: d11)")
    args = parser.parse_args(argv)
    try:
        params, profile = preset(args.preset)
    except ValueError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    try:  # before the cooldowns run, so that a bad folder loses no work
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"{parser.prog}: error: --out {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    rows = sensitivity_table(params, profile)
    write_csv(rows, args.out / CSV_NAME)
    plot_tornado(rows, args.out / FIG_NAME, args.preset)
    write_page(rows, args.out / MD_NAME, args.preset, params)
    print(markdown_table(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
