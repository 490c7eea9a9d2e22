"""What the heaters of a faulted plant allow at best: the lower bound of every controller
on the mid-span peak-to-peak, beside what the controllers achieve (regenerates
``docs/limits.md`` and ``docs/limits.csv``).

    python -m orchestration.analysis.limits [--out docs] [--window-h 24] [--block-steps 30]
                                            [--no-station-cap]

For each case (a Table 1 row's worst scenario, on the nominal plant and on the
campaign's variability draw of it) it solves the linear programme of
:func:`turbineshell.core.limits.schedule_bound`: the smallest mid-span peak-to-peak
over the first ``--window-h`` hours that any schedule of the heaters left can give,
with the blankets held below their rating. It is the designed experiment behind a
claim that a row is a physical limit: a bound above the paper's value proves it. A
bound below it does not prove the row within reach (it is a lower bound); it shows
that the heaters impose no floor there. Beside it, the paper's and the robust
controller on the same plant (the compiled kernel), over the same window and the whole
300 h cooldown. A second bound holds every station's |deflection| at the constrained
instants within the robust controller's largest over the window: whether any controller
could give a smaller mid-span without bowing another station further (the clearance
is every station's, not the mid-span's alone).

Exit status 0, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace

EXIT_OK, EXIT_USAGE = 0, 2
#: The cases: (name, row kind, k, factor, zones, paper %): each the worst scenario of
#: its row in the campaign (docs/campaign/table1-robust.md) before the mid-span loop.
CASES = (
    ("nominal", "loss_lower", 0, 1.0, (), 14.0),
    ("3 failed", "failed", 3, 1.0, (15, 16, 17), 22.0),
    ("4 failed", "failed", 4, 1.0, (14, 15, 16, 17), 22.0),
    ("5 failed", "failed", 5, 1.0, (5, 14, 15, 16, 17), 29.0),
    ("2 air gaps", "airgap", 2, 20.0, (4, 8), 14.0),
    ("lower losses x6", "loss_lower", 0, 6.0, (), 34.0),
)
#: The capped bound where no duty schedule keeps every station within the cap.
NO_SCHEDULE = SimpleNamespace(bound_m=math.inf, relay_schedule_m=math.inf)
#: The blankets' rating [degC] (turbineshell.core.controller.designs.BLANKET_RATING_K).
BLANKET_RATING_C = 1000.0
#: The campaign whose variability draws the cases take.
CAMPAIGN_SEED = 20160101


def case_conditions(kind: str, k: int, factor: float, zones: tuple, draw: int):
    """``(PlantConditions, FaultSchedule)`` of a case under variability draw ``draw`` of
    the campaign (0: the nominal plant)."""
    from turbineshell.scenarios import StudyRow, all_combinations, scenario_key, variability

    row = StudyRow(name=kind, kind=kind, k=k, factor=factor, draws=1, paper_pct=1.0)
    index = all_combinations(row).index(tuple(zones)) if zones else 0
    base = variability(CAMPAIGN_SEED, draw, 20, key=scenario_key(row, index))
    schedule = row.schedule(row.combination(index), 60.0, 20)
    return schedule.conditions(base), schedule


def controller_runs(params, profile, conditions, window_s: float, peak_m: float):
    """Peak-to-peak [%] of the paper's and the robust controller, over the window and
    over the whole cooldown, and the largest |deflection| at any station over the
    window [m]: ``{name: (window %, cooldown %, station m)}``."""
    from turbineshell.batch import simulate_batch
    from turbineshell.core.controller import controller_preset
    from turbineshell.core.units import COOLDOWN_S, percent_of

    out = {}
    for name in ("paper", "robust"):
        cp = controller_preset(name, params)
        values = []
        for duration in (window_s, COOLDOWN_S):
            summary, _ = simulate_batch(params, profile, cp, [conditions],
                                        duration_s=duration)
            values.append(float(percent_of(summary.mid_max_m[0] - summary.mid_min_m[0],
                                           peak_m)))
            if duration == window_s:
                station_m = float(summary.abs_max_m[0])
        out[name] = (*values, station_m)
    return out


def run(window_h: float, block_steps: int, station_cap: bool = True, log=print
        ) -> list[dict]:
    """Every case of :data:`CASES`, nominal plant and campaign draw 1 (with
    ``station_cap``, also the bound with the stations held within the robust
    controller's largest |deflection|)."""
    from dataclasses import replace

    from turbineshell.core import preset
    from turbineshell.core.closed_loop import uncontrolled_peak_m
    from turbineshell.core.limits import NoSchedule, schedule_bound
    from turbineshell.core.units import celsius_to_kelvin, percent_of

    params, profile = preset()
    params = replace(params, isolation_contactors=True)
    peak = uncontrolled_peak_m(params, profile)
    out = []
    for name, kind, k, factor, zones, paper in CASES:
        for draw in (0, 1):
            conditions, schedule = case_conditions(kind, k, factor, zones, draw)
            t0 = time.perf_counter()
            common = dict(window_s=window_h * 3600.0, block_steps=block_steps,
                          blanket_max_K=celsius_to_kelvin(BLANKET_RATING_C))
            bound = schedule_bound(params, conditions, profile, **common)
            solved = time.perf_counter() - t0
            runs = controller_runs(params, profile, conditions, window_h * 3600.0, peak)
            capped = None
            if station_cap:  # the robust controller's largest at a station, as a cap
                try:
                    capped = schedule_bound(params, conditions, profile,
                                            station_cap_m=runs["robust"][2], **common)
                except NoSchedule:  # no duty schedule meets the cap: no finite bound
                    capped = NO_SCHEDULE
            faults = "none" if kind == "loss_lower" and factor == 1.0 else " ".join(
                schedule.specs)
            entry = {"case": name, "faults": faults,
                     "relay_schedule_pct": float(percent_of(bound.relay_schedule_m, peak)),
                     "draw": draw, "paper_pct": paper,
                     "bound_pct": float(percent_of(bound.bound_m, peak)),
                     "hottest_blanket_C": bound.blanket_max_K - 273.15,
                     "paper_window_pct": runs["paper"][0], "paper_pct_300h": runs["paper"][1],
                     "robust_window_pct": runs["robust"][0],
                     "robust_pct_300h": runs["robust"][1],
                     "robust_station_pct": float(percent_of(runs["robust"][2], peak)),
                     "capped_bound_pct": (float(percent_of(capped.bound_m, peak))
                                          if capped else float("nan")),
                     "capped_relay_schedule_pct": (
                         float(percent_of(capped.relay_schedule_m, peak))
                         if capped else float("nan")),
                     "solve_s": solved}
            out.append(entry)
            log(f"{name} (draw {draw}): bound {entry['bound_pct']:.2f} %, with the "
                f"stations within {entry['robust_station_pct']:.1f} % "
                f"{entry['capped_bound_pct']:.2f} %, robust "
                f"{entry['robust_window_pct']:.1f} % over {window_h:g} h "
                f"({time.perf_counter() - t0:.0f} s)")
    return out


def write(results: list[dict], out: Path, command: str, window_h: float, block_steps: int
          ) -> list[Path]:
    """``limits.md`` and ``limits.csv`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "limits.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(results[0]))
        w.writeheader()
        w.writerows(results)
    lines = [
        "# What the heaters allow: a lower bound of every controller",
        "",
        f"Generated by `{command}` (`orchestration/analysis/limits.py`); the numbers are",
        "that run's.",
        "",
        "The plant is linear, so the mid-span deflection is the free cooldown plus the",
        "heaters' responses. The smallest mid-span peak-to-peak any schedule of the",
        "heaters left can give bounds every controller from below, whatever it measures",
        "or knows (`turbineshell.core.limits.schedule_bound`). Three relaxations make it",
        "a linear programme and can only lower it: duties in [0, 1] for the relays'",
        f"on/off, the deflection constrained every {block_steps} steps "
        f"({block_steps} min) only, and the first {window_h:g} h of the cooldown only.",
        f"The blankets are held below their rating, {BLANKET_RATING_C:g} °C. Failed",
        "heaters are absent, and so is the isolation contactor's stuck relay; the fault",
        "is known from t = 0.",
        "",
        "A bound above the paper's value would prove a row out of reach. A bound below",
        "it is not a proof that the row is within reach (it is a lower bound): it shows",
        "that the heaters impose no floor there. The controllers' columns are the same",
        "plant through the compiled kernel; draw 1 is the campaign's variability draw",
        "of the scenario (seed 20160101), draw 0 the nominal plant.",
        "",
        "The capped bound holds every station's |deflection| at the constrained instants",
        "within the robust controller's largest over the window (its column, in % of the",
        "uncontrolled mid-span peak): whether any controller could give a smaller mid-span",
        "without bowing another station further than the robust controller does.",
        "",
        f"| case | faults | draw | paper % | bound % ({window_h:g} h) | capped bound % "
        f"| robust's largest station % | hottest blanket °C "
        f"| paper controller % ({window_h:g} h / 300 h) | robust % ({window_h:g} h / 300 h) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(f"| {r['case']} | `{r['faults']}` | {r['draw']} | {r['paper_pct']:g} | "
                     f"{r['bound_pct']:.2f} | {_capped_cell(r['capped_bound_pct'])} | "
                     f"{r['robust_station_pct']:.1f} | {r['hottest_blanket_C']:.0f} | "
                     f"{r['paper_window_pct']:.1f} / {r['paper_pct_300h']:.1f} | "
                     f"{r['robust_window_pct']:.1f} / {r['robust_pct_300h']:.1f} |")
    worst = max(r["bound_pct"] for r in results)
    capped = [r["capped_bound_pct"] for r in results
              if not math.isnan(r["capped_bound_pct"])]  # NaN: not computed
    lines += [
        "",
        (f"The largest bound is {worst:.2f} %; with the stations capped, no duty schedule "
         "meets the cap in a case marked so: there the cap is out of reach of any controller"
         if capped and math.isinf(max(capped)) else
         f"The largest bound is {worst:.2f} %"
         + (f", {max(capped):.2f} % with the stations capped" if capped else "")
         + ": the heaters impose no floor on these rows"),
        "within the window. The programme's own schedule is no controller: it knows",
        "the plant and the fault from t = 0, and its deflection is pinned only at the",
        "constrained instants (`ScheduleBound.relay_schedule_m` realises it as on/off",
        "relays and measures it at every step).",
        "",
    ]
    md_path = out / "limits.md"
    md_path.write_text("\n".join(lines))
    return [md_path, csv_path]


def _capped_cell(pct: float) -> str:
    """The capped bound as the table shows it (infinite: no schedule meets the cap)."""
    return "no schedule" if math.isinf(pct) else f"{pct:.2f}"


def main(argv=None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(
        prog="python -m orchestration.analysis.limits",
        description="Lower bound of every controller on the mid-span peak-to-peak of the "
                    "Table 1 rows' worst scenarios (a linear programme over the heaters' "
                    "duties), beside the paper's and the robust controller.",
        epilog="exit status: 0 done, 2 bad arguments")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    parser.add_argument("--window-h", type=float, default=24.0,
                        help="hours of the cooldown the bound constrains (1..300, "
                             "default 24)")
    parser.add_argument("--block-steps", type=int, default=30,
                        help="60 s steps between the constrained instants (1..600, "
                             "default 30)")
    parser.add_argument("--no-station-cap", action="store_true",
                        help="skip the second bound, with the stations held within the "
                             "robust controller's largest deflection (about twice as fast)")
    args = parser.parse_args(argv)
    if not 1.0 <= args.window_h <= 300.0:
        parser.error(f"--window-h {args.window_h:g} is outside 1..300")
    if not 1 <= args.block_steps <= 600:
        parser.error(f"--block-steps {args.block_steps} is outside 1..600")
    from orchestration.case.folders import refuse_unwritable_out

    refuse_unwritable_out(parser, args.out)
    results = run(args.window_h, args.block_steps, not args.no_station_cap)
    command = "python -m orchestration.analysis.limits" + (
        "" if args.window_h == 24.0 else f" --window-h {args.window_h:g}") + (
        "" if args.block_steps == 30 else f" --block-steps {args.block_steps}") + (
        " --no-station-cap" if args.no_station_cap else "")
    for path in write(results, args.out, command, args.window_h, args.block_steps):
        print(path)
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
