"""The design study of the ``robust`` controller's outer loop (regenerates its doc page).

    python -m orchestration.analysis.design [--out docs] [--draws 1]

What it decides, from the plant model (the compiled campaign kernel on the
physics core, the same closed loop the FMUs run):

1. **The relay band, the prediction gain and the proportional gain**, from the
   relay budget: every band of :data:`BANDS` with every prediction gain of
   :data:`GAINS` (how much of the heat held in the blankets the outer loop's
   proportional part counts, :func:`turbineshell.core.rules.committed_temperature`)
   and every proportional gain of :data:`PROPORTIONAL_GAINS`, on the rows where
   every heater works and the relays' ripple is the whole deflection: the nominal
   300 h cooldown, :data:`NOMINAL_DRAWS` variability draws of it and the design
   set's two air gaps (a blanket that passes on little of its heat). Admissible: a
   triple whose relay operations, nominal and in every draw, stay within 1.5x the
   paper's controller's nominal ones and whose nominal cooldown stays within the
   paper's 14 %. Chosen: the admissible triple with the lowest mean of the worst
   case over the draws and the worst case over the air gaps (both against the
   paper's 14 %). The integral gain is held at :data:`STAGE1_INTEGRAL` here. Each
   60 s pulse of a 34 kW heater puts ~2 MJ into an element, and a deflection
   estimate that sees a pulse only once the blanket has passed it on keeps the
   relays of a half switching together.
2. **The integral gain matrix K_i**, structure and rate: every structure of
   :data:`turbineshell.core.controller.INTEGRAL_STRUCTURES` (diagonal, the one
   or two strongest modes of the station sensitivity S, Tikhonov-regularised
   inverses of S, and those weighted towards the mid-span) at every rate of
   :data:`RATES`, on a design set of the paper's
   study (every 1 and 2 failed heaters, the runs of 3, 4 and 5 adjacent failed
   heaters in one half, 1 and 2 stuck relays, 2 air gaps, the x6 and x7 losses,
   the nominal plant, each under ``--draws`` variability draws), the station loop
   alone (no loop under lost authority). The score of a
   candidate is the mean over the rows of each row's worst case relative to the
   paper's Table 1 value (``worst % / paper %``, 1 = at the table); the lowest
   score wins.
3. **The outer loop under lost authority**: with the chosen K_i, every integral rate
   of :data:`ALLOCATION_RATES` with every proportional gain of
   :data:`ALLOCATION_GAINS` and every station weight of :data:`ALLOCATION_WEIGHTS`
   of the loop that takes over once :data:`ALLOCATION_MIN_ZONES` zones are out of
   the allocation (it descends the squared mid-span error plus the weight times each
   station's, :attr:`ControllerParameters.allocation_station_weight`) and every
   prediction gain of its own of :data:`ALLOCATION_PREDICTION_GAINS`, on the same
   design set, beside the station-by-station loop alone (rate 0).
   Admissible: a pair whose median relay operations in every design row stay
   within the relay budget, or within what the station loop already takes in that
   row where that is more (the mid-span's proportional part chatters the relays
   at high gain), and whose largest deflection at any station, worst over each
   row, stays within :data:`STATION_DEFLECTION_MARGIN` of the station loop's: the
   mid-span is Table 1's measure, the clearance is every station's. Chosen: the
   lowest score among the admissible, the station loop if none is.
4. **The exchange order**, verified: the chosen design through the three FMUs
   (fmpy), nominal and with a relay stuck closed from 50 h, with the commands
   reaching the plant in the step they are computed for (Gauss-Seidel, the
   project's master) and one step late (Jacobi, libcosim's order).

It writes ``controller-design.md`` and ``controller-design.csv`` to ``--out``
(``--workers`` processes score the candidates side by side) and exits 1 if the
winner is not :data:`turbineshell.core.controller.ROBUST_DESIGN`
(update it, then run again), 0 if it is, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

EXIT_OK, EXIT_CHANGED, EXIT_USAGE = 0, 1, 2
#: Relay bands studied [K].
BANDS = (2.0, 1.75, 1.5, 1.25, 1.0)
#: Prediction gains studied [-] (0: the reading alone; 1: all the heat the blanket holds).
GAINS = (0.0, 0.5, 1.0, 1.5, 2.0)
#: Proportional gains of the station loop studied [K/mm] (50: the paper's).
PROPORTIONAL_GAINS = (50.0, 75.0, 100.0, 150.0)
#: The integral gain matrix of stage 1, which stage 2 then chooses: (structure, rate
#: [K/(mm h)]), the previous study's (commit ca1b0f0), so the study does not depend on
#: the preset it checks.
STAGE1_INTEGRAL = ("midspan-4", 300.0)
#: The design row beside the nominal draws in the band and gain study (full authority).
RIPPLE_ROW = "2 air gaps"
#: The paper's value for the air-gap row, which its nominal cooldown cannot exceed [%].
RIPPLE_PAPER_PCT = 14.0
#: Variability draws of the nominal cooldown in the band and gain study.
NOMINAL_DRAWS = 20
#: The relay budget: relay operations at most this multiple of the paper's, nominal.
RELAY_BUDGET = 1.5
#: Integral rates [1/h], proportional gains [-] and station weights [-] of the loop
#: under lost authority studied (weight 0: the mid-span alone).
ALLOCATION_RATES = (20.0, 40.0)
ALLOCATION_GAINS = (4.0,)
ALLOCATION_WEIGHTS = (0.0, 0.05, 0.1)
#: The loop under lost authority's own prediction gains studied [-].
ALLOCATION_PREDICTION_GAINS = (0.5, 1.5)
#: Zones out of the allocation at which the loop takes over, studied [-].
ALLOCATION_MIN_ZONES = (1, 2)
#: How much more than the station loop's the largest deflection at any station of a
#: loop under lost authority may be, worst over each design row [-].
STATION_DEFLECTION_MARGIN = 1.1
#: The exchange-order check: (name, faults) through the FMUs in both schemes.
EXCHANGE_CASES = (("nominal", ()), ("stuck_on:7@50h", ("stuck_on:7@50h",)))
#: The exchange-order ensemble: the nominal cooldown from this many hot shutdowns whose
#: peak temperatures lie :data:`EXCHANGE_NUDGE_K` apart, under both schemes in
#: process. One run's peak-to-peak is the extreme of a relay limit cycle whose phase a
#: microkelvin moves, so the schemes are compared on the ensemble's median and 90th
#: percentile (its worst, one start's extreme, is reported).
EXCHANGE_ENSEMBLE = 48
EXCHANGE_NUDGE_K = 1e-6
#: How much larger the Jacobi ensemble's median and 90th percentile may be than
#: Gauss-Seidel's [-] (issue 23: within 10 %).
EXCHANGE_MARGIN = 1.1
#: Integral rates studied [K/(mm h)].
RATES = (30.0, 100.0, 300.0, 1000.0)
#: The design set: (row name, kind, k, factor, paper %, adjacent only). "Adjacent" rows
#: hold only the runs of k consecutive zones in one half, where the campaign's 3-5
#: failed rows have their worst cases (all their combinations would be 21,489 runs).
DESIGN_ROWS = (
    ("nominal", "loss_lower", 0, 1.0, 22.0, False),
    ("1 failed", "failed", 1, 1.0, 22.0, False),
    ("2 failed", "failed", 2, 1.0, 22.0, False),
    ("3 adjacent failed", "failed", 3, 1.0, 22.0, True),
    ("4 adjacent failed", "failed", 4, 1.0, 22.0, True),
    ("5 adjacent failed", "failed", 5, 1.0, 29.0, True),
    ("1 stuck on", "stuck_on", 1, 1.0, 22.0, False),
    ("2 stuck on", "stuck_on", 2, 1.0, 30.0, False),
    ("2 air gaps", "airgap", 2, 20.0, 14.0, False),
    ("lower losses x6", "loss_lower", 0, 6.0, 34.0, False),
    ("lower losses x7", "loss_lower", 0, 7.0, 68.0, False),
)
SEED = 20161212  # not the campaign's seed: the design set is not the validation set
#: The numbers of each design row in controller-design.csv (a column ``<row> <name>``):
#: the worst peak-to-peak [%] and the median relay operations over its scenarios.
CSV_METRICS = ("worst_pct", "median_relay_operations_total")


def design_rows(draws: int):
    """``[(StudyRow, combination indices)]`` of the design set."""
    from turbineshell.scenarios import StudyRow, all_combinations

    out = []
    for name, kind, k, factor, paper, adjacent in DESIGN_ROWS:
        row = StudyRow(name=name, kind=kind, k=k, factor=factor,
                       draws=draws if kind in ("failed", "stuck_on", "airgap") else 10 * draws,
                       paper_pct=paper)
        indices = range(row.n_combinations)
        if adjacent:  # consecutive zones within one half (1-10 upper, 11-20 lower)
            indices = [i for i, combo in enumerate(all_combinations(row))
                       if combo[-1] - combo[0] == k - 1 and (combo[0] - 1) // 10 ==
                       (combo[-1] - 1) // 10]
        out.append((row, list(indices)))
    return out


def evaluate(cp, rows, params, profile, peak_m) -> dict[str, dict]:
    """Worst and median peak-to-peak [%] and median relay operations of each row."""
    from turbineshell.batch import simulate_batch
    from turbineshell.core.units import percent_of
    from turbineshell.scenarios import run_batch

    scenarios = [(row, index, draw) for row, indices in rows for index in indices
                 for draw in (range(1, row.draws + 1) if row.draws else (0,))]
    m = run_batch(params, profile, cp, scenarios, SEED, engine=simulate_batch)
    ppk = percent_of(m["peak_to_peak_m"], peak_m)  # peak_to_peak_pct of every scenario
    names = np.array([row.name for row, _, _ in scenarios])
    out = {}
    for row, _ in rows:
        sel = names == row.name
        out[row.name] = {"worst_pct": float(ppk[sel].max()),
                         "worst_station_pct": float(percent_of(m["abs_max_m"][sel],
                                                               peak_m).max()),
                         "median_pct": float(np.median(ppk[sel])),
                         "median_relay_operations_total": float(
                             np.median(m["relay_operations_total"][sel])),
                         "false_alarms": int(m["false_alarms"][sel].sum()),
                         "paper_pct": row.paper_pct}
    return out


def score(result: dict[str, dict]) -> float:
    """Mean over the rows of the worst case relative to the paper's value (1 = at the
    paper's table)."""
    return float(np.mean([r["worst_pct"] / r["paper_pct"] for r in result.values()]))


def worst_ratio(result: dict[str, dict]) -> float:
    """The row furthest above the paper's table, relative to it."""
    return max(r["worst_pct"] / r["paper_pct"] for r in result.values())


def nominal_run(cp, params, profile, peak_m) -> tuple[float, int, float]:
    """Peak-to-peak [%], relay operations and the busiest zone's relay operations per
    day of the nominal 300 h cooldown."""
    from turbineshell.batch import simulate_batch
    from turbineshell.core import PlantConditions
    from turbineshell.core.results import reported_metrics
    from turbineshell.core.units import COOLDOWN_S

    summary, _ = simulate_batch(params, profile, cp, [PlantConditions()],
                                duration_s=COOLDOWN_S)
    metrics = reported_metrics(summary, 0, peak_m, COOLDOWN_S)
    return (metrics["peak_to_peak_pct"], metrics["relay_operations_total"],
            metrics["relay_operations_per_zone_per_day_max"])


def nominal_draws(cp, params, profile, peak_m, draws: int) -> tuple[np.ndarray, np.ndarray]:
    """Peak-to-peak [%] and relay operations of ``draws`` variability draws of the
    nominal cooldown (the design set's seed)."""
    from turbineshell.batch import simulate_batch
    from turbineshell.core.units import percent_of
    from turbineshell.scenarios import StudyRow, run_batch

    row = StudyRow(name="nominal", kind="loss_lower", k=0, factor=1.0, draws=draws,
                   paper_pct=22.0)
    m = run_batch(params, profile, cp, [(row, 0, d) for d in range(1, draws + 1)], SEED,
                  engine=simulate_batch)
    return percent_of(m["peak_to_peak_m"], peak_m), m["relay_operations_total"]


def station_loop(design, **changes):
    """``design`` (a ``RobustDesign``) with ``changes`` and without a loop under lost
    authority: the station-by-station loop whatever the faults, its own lead in place of
    the other loop's (what stages 1 and 2 score, and stage 3's reference)."""
    design = replace(design, **changes)
    return replace(design, allocation_rate_per_h=0.0, allocation_proportional=0.0,
                   allocation_station_weight=0.0, allocation_min_zones_out=1,
                   allocation_prediction_gain=design.prediction_gain)


def _map(function, jobs: list, workers: int) -> list:
    """``function`` of every job, in order, ``workers`` processes side by side (1: in
    this one)."""
    if workers <= 1 or len(jobs) <= 1:
        return [function(job) for job in jobs]
    # spawned, not forked: a fork would copy this process's BLAS and numba threads
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        return list(pool.map(function, jobs))


def _score_designs(designs, rows, params, profile, peak_m, workers: int) -> list[dict]:
    """:func:`evaluate` of every design of ``designs`` (``RobustDesign``) on ``rows``."""
    return _map(_evaluate_design, [(d, rows, params, profile, peak_m) for d in designs],
                workers)


def _evaluate_design(job) -> dict:
    design, rows, params, profile, peak_m = job
    return evaluate(design.parameters(params), rows, params, profile, peak_m)


def _ripple_entry(job) -> dict:
    """Stage 1's numbers of one design: nominal, over the draws and on the ripple row."""
    design, ripple_rows, params, profile, peak_m, paper_total = job
    cp = design.parameters(params)
    pct, total, busiest = nominal_run(cp, params, profile, peak_m)
    draw_pct, draw_ops = nominal_draws(cp, params, profile, peak_m, NOMINAL_DRAWS)
    ripple = evaluate(cp, ripple_rows, params, profile, peak_m)[RIPPLE_ROW]
    entry = {"band_K": design.hysteresis_K, "gain": design.prediction_gain,
             "proportional_K_per_mm": design.proportional_K_per_mm, "nominal_pct": pct,
             "relay_operations_total": total,
             "relay_operations_ratio": total / paper_total,
             "busiest_zone_per_day": busiest,
             "draws_median_pct": float(np.median(draw_pct)),
             "draws_worst_pct": float(draw_pct.max()),
             "draws_max_ratio": float(draw_ops.max()) / paper_total,
             "ripple_worst_pct": ripple["worst_pct"]}
    entry["worst_pct"] = max(entry["draws_worst_pct"], entry["ripple_worst_pct"])
    entry["mean_worst_pct"] = 0.5 * (entry["draws_worst_pct"] + entry["ripple_worst_pct"])
    entry["within_budget"] = max(entry["relay_operations_ratio"],
                                 entry["draws_max_ratio"]) <= RELAY_BUDGET
    entry["admissible"] = entry["within_budget"] and pct <= RIPPLE_PAPER_PCT
    return entry


def band_and_gain(params, profile, peak_m, paper_total: int, rows, log=print,
                  workers: int = 1) -> list[dict]:
    """Stage 1: every band of :data:`BANDS` with every gain of :data:`GAINS` and every
    proportional gain of :data:`PROPORTIONAL_GAINS`, nominal, over
    :data:`NOMINAL_DRAWS` draws and on the design set's :data:`RIPPLE_ROW` (see the
    module docstring)."""
    from turbineshell.core.controller import ROBUST_DESIGN

    ripple_rows = [(row, ix) for row, ix in rows if row.name == RIPPLE_ROW]
    # with STAGE1_INTEGRAL: nothing here on the preset it chooses
    structure, rate = STAGE1_INTEGRAL
    designs = [station_loop(ROBUST_DESIGN, structure=structure, integral_rate_K_per_mm_h=rate,
                            hysteresis_K=band, prediction_gain=gain, proportional_K_per_mm=k)
               for gain, band, k in itertools.product(GAINS, BANDS, PROPORTIONAL_GAINS)]
    out = _map(_ripple_entry, [(d, ripple_rows, params, profile, peak_m, paper_total)
                               for d in designs], workers)
    for e in out:
        log(f"gain {e['gain']:g}, band {e['band_K']:g} K, {e['proportional_K_per_mm']:g} "
            f"K/mm: nominal {e['nominal_pct']:.1f} % at {e['relay_operations_ratio']:.2f}x "
            f"the paper's relay operations; draws median {e['draws_median_pct']:.1f} %, "
            f"worst {e['draws_worst_pct']:.1f} %, operations up to "
            f"{e['draws_max_ratio']:.2f}x; {RIPPLE_ROW} worst {e['ripple_worst_pct']:.1f} %")
    return out


def exchange_order(cp, peak_m, log=print) -> list[dict]:
    """Stage 4: ``cp`` through the three FMUs, :data:`EXCHANGE_CASES` under both exchange
    schemes: peak-to-peak [%] and relay operations of each."""
    from orchestration.case.study import controller_fmu_parameters
    from orchestration.cosim.master import SCHEMES, run_cosimulation
    from orchestration.interop.fmus import ensure_built
    from turbineshell.core.units import COOLDOWN_S, percent_of
    from turbineshell.faults import parse_faults

    fmus = ensure_built()
    out = []
    for name, specs in EXCHANGE_CASES:
        entry = {"case": name}
        for scheme in SCHEMES:
            trajectory = run_cosimulation(fmus, duration_s=COOLDOWN_S, dt_s=60.0,
                                          controller_parameters=controller_fmu_parameters(cp),
                                          faults=parse_faults(specs), scheme=scheme)
            mid = trajectory.deflection_m[:, -1, 0]
            entry[scheme] = {"pct": float(percent_of(mid.max() - mid.min(), peak_m)),
                             "relay_operations_total": int(trajectory.relay_operations.sum())}
        entry["jacobi_vs_gauss_seidel"] = (entry["jacobi"]["pct"]
                                           / entry["gauss-seidel"]["pct"] - 1.0)
        out.append(entry)
        log(f"{name}: Gauss-Seidel {entry['gauss-seidel']['pct']:.1f} %, Jacobi "
            f"{entry['jacobi']['pct']:.1f} % ({100 * entry['jacobi_vs_gauss_seidel']:+.1f} %)")
    return out


def exchange_ensemble(cp, params, profile, peak_m, workers: int = 1) -> dict:
    """Stage 4's ensemble: ``cp`` on the nominal cooldown from
    :data:`EXCHANGE_ENSEMBLE` hot shutdowns nudged by :data:`EXCHANGE_NUDGE_K` in their
    peak temperature, in process under both exchange schemes: per scheme the
    peak-to-peak of every start [%] and its median, 90th percentile and worst, the ratios
    of Jacobi's to Gauss-Seidel's and whether the median's and the percentile's are
    within :data:`EXCHANGE_MARGIN`."""
    from turbineshell.core.closed_loop import SCHEMES

    jobs = [(cp, params, replace(profile, peak_K=profile.peak_K + i * EXCHANGE_NUDGE_K),
             peak_m, scheme) for scheme in SCHEMES for i in range(EXCHANGE_ENSEMBLE)]
    pct = np.array(_map(_exchange_run, jobs, workers)).reshape(len(SCHEMES), -1)
    out = {scheme: {"pct": row.tolist(), "median_pct": float(np.median(row)),
                    "p90_pct": float(np.percentile(row, 90)), "worst_pct": float(row.max())}
           for scheme, row in zip(SCHEMES, pct, strict=True)}
    gs, jc = out["gauss-seidel"], out["jacobi"]
    for key in ("median", "p90", "worst"):
        out[f"{key}_ratio"] = jc[f"{key}_pct"] / gs[f"{key}_pct"]
    out["within"] = max(out["median_ratio"], out["p90_ratio"]) <= EXCHANGE_MARGIN
    return out


def _exchange_run(job) -> float:
    """Peak-to-peak [%] of one nominal cooldown in process under one exchange scheme."""
    from turbineshell.core.closed_loop import simulate
    from turbineshell.core.units import percent_of

    cp, params, profile, peak_m, scheme = job
    summary, _ = simulate(params, profile, cp, n_runs=1, scheme=scheme, track_hold=False)
    return float(percent_of(summary.mid_max_m[0] - summary.mid_min_m[0], peak_m))


def allocation_grid(design, rows, params, profile, peak_m, paper_total: int, log=print,
                    workers: int = 1) -> list[tuple]:
    """Stage 3: the station loop alone and the loop under lost authority at every rate
    of :data:`ALLOCATION_RATES` with every gain of :data:`ALLOCATION_GAINS`, every
    weight of :data:`ALLOCATION_WEIGHTS` and every prediction gain of
    :data:`ALLOCATION_PREDICTION_GAINS`, on ``design``: ``[(design, result, score,
    admissible)]``, the station loop first."""
    station = station_loop(design)
    candidates = [replace(design, allocation_rate_per_h=rate, allocation_proportional=gain,
                          allocation_station_weight=weight, allocation_min_zones_out=zones,
                          allocation_prediction_gain=lead)
                  for zones, rate, gain, weight, lead in itertools.product(
                      ALLOCATION_MIN_ZONES, ALLOCATION_RATES, ALLOCATION_GAINS,
                      ALLOCATION_WEIGHTS, ALLOCATION_PREDICTION_GAINS)]
    base, *results = _score_designs([station] + candidates, rows, params, profile, peak_m,
                                    workers)
    # a row's budget: the relay budget, or what the station loop already takes there
    budget = {name: max(RELAY_BUDGET * paper_total, r["median_relay_operations_total"])
              for name, r in base.items()}
    out = [(station, base, score(base), True)]
    log(f"station loop alone: score {score(base):.3f}, largest station deflection "
        f"{max(r['worst_station_pct'] for r in base.values()):.1f} %")
    for candidate, result in zip(candidates, results, strict=True):
        ops = max(r["median_relay_operations_total"] / budget[name]
                  for name, r in result.items())
        bow = max(r["worst_station_pct"] / base[name]["worst_station_pct"]
                  for name, r in result.items())
        out.append((candidate, result, score(result),
                    ops <= 1.0 and bow <= STATION_DEFLECTION_MARGIN))
        log(f"allocation from {candidate.allocation_min_zones_out} zones out, "
            f"{candidate.allocation_rate_per_h:g}/h, gain "
            f"{candidate.allocation_proportional:g}, weight "
            f"{candidate.allocation_station_weight:g}, prediction gain "
            f"{candidate.allocation_prediction_gain:g}: score {score(result):.3f}, median "
            f"relay operations up to {ops:.2f}x a row's budget, station deflection up to "
            f"{bow:.2f}x the station loop's")
    return out


def run_study(draws: int, log=print, schemes: bool = True, workers: int = 1):
    """Score every candidate design over the design set; returns the study."""
    from turbineshell.core import preset
    from turbineshell.core.closed_loop import uncontrolled_peak_m
    from turbineshell.core.controller import (
        INTEGRAL_STRUCTURES,
        ROBUST_DESIGN,
        controller_preset,
    )

    params, profile = preset()
    peak = uncontrolled_peak_m(params, profile)
    paper_pct, paper_total, _ = nominal_run(controller_preset("paper"), params, profile,
                                            peak)
    log(f"paper controller, nominal: {paper_pct:.1f} %, {paper_total} relay operations")
    rows = design_rows(draws)
    bands = band_and_gain(params, profile, peak, paper_total, rows, log, workers)
    chosen = min((b for b in bands if b["admissible"]), key=lambda b: b["mean_worst_pct"])
    chosen_band, chosen_gain = chosen["band_K"], chosen["gain"]
    chosen_k = chosen["proportional_K_per_mm"]
    log(f"chosen: band {chosen_band:g} K, prediction gain {chosen_gain:g}, "
        f"{chosen_k:g} K/mm")
    # stage 3 designs the loop under lost authority on the chosen station loop
    designs = [station_loop(ROBUST_DESIGN, structure=structure, integral_rate_K_per_mm_h=rate,
                            hysteresis_K=chosen_band, prediction_gain=chosen_gain,
                            proportional_K_per_mm=chosen_k)
               for structure in INTEGRAL_STRUCTURES for rate in RATES]
    results = _score_designs(designs, rows, params, profile, peak, workers)
    candidates = [(d, r, score(r)) for d, r in zip(designs, results, strict=True)]
    for design, result, s in candidates:
        log(f"{design.structure:13s} {design.integral_rate_K_per_mm_h:5g} K/(mm h): score "
            f"{s:.3f}, worst row {worst_ratio(result):.2f}")
    best_ki = min(candidates, key=lambda c: c[2])
    allocations = allocation_grid(best_ki[0], rows, params, profile, peak, paper_total, log,
                                  workers)
    admissible = sorted((a for a in allocations if a[3]), key=lambda c: c[2])
    best, ensembles = admissible[0][:3], []
    # in score order, the first design whose benefit survives a Jacobi master
    for candidate in admissible if schemes else ():
        ensemble = exchange_ensemble(candidate[0].parameters(params), params, profile, peak,
                                     workers)
        ensembles.append((candidate[0], ensemble))
        log(f"exchange ensemble, score {candidate[2]:.3f}: Gauss-Seidel median "
            f"{ensemble['gauss-seidel']['median_pct']:.2f} %, 90th percentile "
            f"{ensemble['gauss-seidel']['p90_pct']:.2f} %; Jacobi median "
            f"{ensemble['jacobi']['median_pct']:.2f} %, 90th percentile "
            f"{ensemble['jacobi']['p90_pct']:.2f} %")
        if ensemble["within"]:
            best = candidate[:3]
            break
    else:
        if schemes:
            log("no admissible design keeps its benefit under a Jacobi master: the best "
                "score stays chosen")
    exchange = exchange_order(best[0].parameters(params), peak, log) if schemes else []
    return {"paper_nominal_pct": paper_pct, "paper_relay_operations_total": paper_total,
            "bands": bands, "chosen": chosen,
            "chosen_band": chosen_band, "chosen_gain": chosen_gain,
            "chosen_proportional": chosen_k,
            "candidates": candidates, "best_ki": best_ki, "allocations": allocations,
            "best": best, "exchange": exchange, "ensembles": ensembles,
            "preset": ROBUST_DESIGN, "rows": rows}


def write(study: dict, out: Path, command: str) -> list[Path]:
    """Write the study as CSV and Markdown into ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    names = [r.name for r, _ in study["rows"]]
    csv_path = out / "controller-design.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["stage", "structure", "rate_K_per_mm_h", "band_K", "prediction_gain",
                    "proportional_K_per_mm", "allocation_rate_per_h",
                    "allocation_proportional", "allocation_station_weight",
                    "allocation_prediction_gain", "allocation_min_zones_out", "score", *(
                        f"{n} {k}" for n in names for k in CSV_METRICS)])
        stages = [("integral", c) for c in study["candidates"]] + [
            ("allocation", a[:3]) for a in study["allocations"]]
        for stage, (design, result, s) in stages:
            w.writerow([stage, design.structure, design.integral_rate_K_per_mm_h,
                        design.hysteresis_K, design.prediction_gain,
                        design.proportional_K_per_mm, design.allocation_rate_per_h,
                        design.allocation_proportional, design.allocation_station_weight,
                        design.allocation_prediction_gain, design.allocation_min_zones_out,
                        f"{s:.4f}",
                        *(f"{result[n][k]:.2f}" for n in names for k in CSV_METRICS)])
    best_ki, result_ki, score_ki = study["best_ki"]
    best, result, best_score = study["best"]
    lines = [
        "# Design of the `robust` controller's outer loop",
        "",
        f"Generated by `{command}` (`orchestration/analysis/design.py`); the numbers are "
        "that run's.",
        "The study runs the compiled campaign kernel on the physics core (the closed loop",
        "the FMUs run) over a design set drawn with its own seed, not the campaign's.",
        "",
        "## Relay band, prediction gain and proportional gain, from the relay budget",
        "",
        f"The paper's controller (2 K band) in the nominal 300 h cooldown: "
        f"{study['paper_nominal_pct']:.1f} % of the uncontrolled peak, "
        f"{study['paper_relay_operations_total']} relay operations.",
        "",
        "The prediction gain is how much of the heat each blanket holds above its element",
        "the outer loop's proportional part counts as already in the element",
        "(`turbineshell.core.rules.committed_temperature`; 0: the reading alone, as the",
        "paper). Each triple on the nominal cooldown, "
        f"{NOMINAL_DRAWS} variability draws of it and the design set's {RIPPLE_ROW}",
        "(every heater works: the relays' ripple is the whole deflection there):",
        "",
        "| gain | band K | K/mm | nominal % | relay operations | × paper's | busiest zone "
        f"/day | draws median % | draws worst % | draws × paper's, max | {RIPPLE_ROW} "
        "worst % |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for b in study["bands"]:
        mark = "" if b["within_budget"] else " (over budget)"
        if b["within_budget"] and not b["admissible"]:
            mark = f" (nominal over {RIPPLE_PAPER_PCT:g} %)"
        lines.append(f"| {b['gain']:g} | {b['band_K']:g} | {b['proportional_K_per_mm']:g} | "
                     f"{b['nominal_pct']:.1f} | "
                     f"{b['relay_operations_total']} | {b['relay_operations_ratio']:.2f} | "
                     f"{b['busiest_zone_per_day']:.0f} | {b['draws_median_pct']:.1f} | "
                     f"{b['draws_worst_pct']:.1f} | {b['draws_max_ratio']:.2f}{mark} | "
                     f"{b['ripple_worst_pct']:.1f} |")
    chosen = study["chosen"]
    admissible = [b for b in study["bands"] if b["admissible"]]
    below = [b for b in study["bands"] if b["worst_pct"] <= RIPPLE_PAPER_PCT]
    cheapest = min(below, key=lambda b: max(b["relay_operations_ratio"],
                                            b["draws_max_ratio"]), default=None)
    lines += [
        "",
        f"Chosen: **band {study['chosen_band']:g} K, prediction gain "
        f"{study['chosen_gain']:g}, {study['chosen_proportional']:g} K/mm**, the lowest "
        f"mean of the worst draw and the worst {RIPPLE_ROW} run among the "
        f"{len(admissible)} triples",
        f"whose relay operations, nominal and in every draw, stay within {RELAY_BUDGET:g}×",
        f"the paper's and whose nominal cooldown is within {RIPPLE_PAPER_PCT:g} %: worst "
        f"draw {chosen['draws_worst_pct']:.1f} %, {RIPPLE_ROW} "
        f"{chosen['ripple_worst_pct']:.1f} %; nominal {chosen['nominal_pct']:.1f} % at "
        f"{chosen['relay_operations_ratio']:.2f}× (at most "
        f"{chosen['draws_max_ratio']:.2f}× over the draws; the busiest zone "
        f"{chosen['busiest_zone_per_day']:.0f} operations per day).",
        "Without the prediction (gain 0) the relays of a half switch together: a pulse",
        "shows in the deflection estimate only as the blanket passes it on, minutes later,",
        "when the references have moved by more than the band (50 K/mm on the pulse's",
        "excursion) and the other half's relays answer; the mid-span follows that limit",
        "cycle while its two-hour mean stays within a few per cent. Counting the heat the",
        "blankets hold shows a pulse when it is sent.",
        "",
        (f"No triple studied is at or below the paper's {RIPPLE_PAPER_PCT:g} % on both the "
         "draws and the air gaps." if cheapest is None else
         f"{len(below)} of the {len(study['bands'])} triples are at or below the paper's "
         f"{RIPPLE_PAPER_PCT:g} % on both the draws and the air gaps; the one with the "
         "fewest relay operations (band "
         f"{cheapest['band_K']:g} K, gain {cheapest['gain']:g}, "
         f"{cheapest['proportional_K_per_mm']:g} K/mm: {cheapest['worst_pct']:.1f} %) takes "
         f"{max(cheapest['relay_operations_ratio'], cheapest['draws_max_ratio']):.2f}× the "
         f"paper's{'' if cheapest['within_budget'] else ', over the budget'}."),
        "",
        "## Integral gain: structure and rate",
        "",
        "Design set (worst case per row over its scenarios): "
        + ", ".join(f"{r.name} ({len(ix) * max(r.draws, 1)})" for r, ix in study["rows"])
        + ".",
        "Score: the mean over the rows of each row's worst case relative to the paper's",
        "Table 1 value (1.00 = at the table); worst row: the largest of those ratios.",
        "The Tikhonov structures are `sigma_1 (S^T S + (w sigma_1)^2 I)^-1 S^T` with weight w.",
        "",
        "| structure | rate K/(mm h) | score | worst row | " + " | ".join(names) + " |",
        "|---|---|---|---|" + "---|" * len(names),
    ]
    for design, res, s in sorted(study["candidates"], key=lambda c: c[2]):
        lines.append(f"| {design.structure} | {design.integral_rate_K_per_mm_h:g} | "
                     f"{s:.3f} | {worst_ratio(res):.2f} | "
                     + " | ".join(f"{res[n]['worst_pct']:.1f}" for n in names) + " |")
    lines += [
        "",
        f"Best: **{best_ki.structure}, {best_ki.integral_rate_K_per_mm_h:g} K/(mm h)** "
        f"(score {score_ki:.3f}, the station loop alone); median relay operations per row: "
        + ", ".join(f"{n} {result_ki[n]['median_relay_operations_total']:.0f}"
                    for n in names) + ".",
        "",
        "Reading the table: S (the estimated deflection at the ten stations per kelvin of",
        "correction) has singular values from 0.06 to below 0.001 mm/K. Inverting only its",
        "one or two strong modes moves whole regions of the shell together and cannot",
        "answer a local cold spot (a failed heater): those rows are the worst. The diagonal",
        "integral lets the stations next to a failed zone take up its share; a regularised",
        "full inverse does the same while it keeps the weak, alternating modes (which",
        "heat-only relays cannot follow and the deflection barely sees) from winding up.",
        "Weighting the stations' errors by their leverage on the mid-span deflection (the",
        "performance measure; `midspan-a`: leverage to the power a) lets the integrators",
        "leave alone station errors that cannot all be cancelled once a run of adjacent",
        "zones has failed, instead of fighting over them: the adjacent-failure rows fall",
        "most. The remaining limits are in `docs/controller.md`.",
        "",
        "## The outer loop under lost authority",
        "",
        "Once zones are out of the allocation (latched heater or thermocouple faults),",
        "the station-by-station loop asks for deflections at every station that the",
        "stations left cannot all give, and compromises on the mid-span. The loop that",
        "takes over (from one zone out, or from two: with one the station partner",
        "carries the whole differential) descends the squared error of the estimated",
        "mid-span plus the station",
        "weight times each zone station's, proportional part and integral, among the",
        "stations that can still move their differential the way the descent asks",
        "(`turbineshell.core.rules.allocation_share`; the other stations' integrals hold;",
        "weight 0: the mid-span alone). Each candidate with the K_i above, on the same",
        "design set, beside the station loop alone (rate 0). Admissible: the relay budget",
        f"on every row's median relay operations ({RELAY_BUDGET:g}× the paper's nominal "
        f"{study['paper_relay_operations_total']}, or the station loop's own median in",
        "that row where that is more), and the largest deflection at any station, worst",
        f"over each row, within {STATION_DEFLECTION_MARGIN:g}× the station loop's: Table 1",
        "measures the mid-span, the clearance is every station's.",
        "",
        "| from zones out | rate 1/h | gain | station weight | prediction gain | score "
        "| worst row | median relay operations, max | largest deflection at a station, % "
        "| admissible | " + " | ".join(names) + " |",
        "|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(names),
    ]
    for design, res, s, admissible in sorted(study["allocations"], key=lambda c: c[2]):
        busiest = max(r["median_relay_operations_total"] for r in res.values())
        bow = max(r["worst_station_pct"] for r in res.values())
        lines.append(f"| {design.allocation_min_zones_out} | "
                     f"{design.allocation_rate_per_h:g} | {design.allocation_proportional:g} "
                     f"| {design.allocation_station_weight:g} | "
                     f"{design.allocation_prediction_gain:g} | {s:.3f} | "
                     f"{worst_ratio(res):.2f} | {busiest:.0f} | {bow:.1f} | "
                     f"{'yes' if admissible else 'no'} | "
                     + " | ".join(f"{res[n]['worst_pct']:.1f}" for n in names) + " |")
    lines += [
        "",
        ("Chosen: **the station loop alone** (no candidate admissible)"
         if best.allocation_rate_per_h == 0 else
         f"Chosen: **from {best.allocation_min_zones_out} zones out, "
         f"{best.allocation_rate_per_h:g}/h, gain {best.allocation_proportional:g}, station "
         f"weight {best.allocation_station_weight:g}, prediction gain "
         f"{best.allocation_prediction_gain:g}**")
        + f" (score {best_score:.3f}); median relay operations per row: "
        + ", ".join(f"{n} {result[n]['median_relay_operations_total']:.0f}" for n in names)
        + ".",
        f"False alarms of the fault detection over the design set: "
        f"{sum(r['false_alarms'] for r in result.values())}.",
        "",
    ]
    if study["exchange"]:
        lines += [
            "## Exchange order",
            "",
            "The chosen design through the three FMUs (fmpy, 300 h, 60 s steps), with the",
            "commands reaching the plant in the step they are computed for (Gauss-Seidel,",
            "the project's master) and one step late with the estimate one step old",
            "(Jacobi, libcosim's order). The controller learns the latency from the power",
            "feedback (`turbineshell.core.rules.latency_vote`) and counts the pulse still",
            "to come; it moves an estimate computed from the last sample's readings to",
            "this sample's.",
            "",
            "| case | Gauss-Seidel % | relay operations | Jacobi % | relay operations "
            "| Jacobi vs Gauss-Seidel |",
            "|---|---|---|---|---|---|",
        ]
        for e in study["exchange"]:
            gs, jc = e["gauss-seidel"], e["jacobi"]
            lines.append(f"| {e['case']} | {gs['pct']:.1f} | {gs['relay_operations_total']} | "
                         f"{jc['pct']:.1f} | {jc['relay_operations_total']} | "
                         f"{100 * e['jacobi_vs_gauss_seidel']:+.1f} % |")
        lines.append("")
    if study.get("ensembles"):
        lines += _ensemble_lines(study["ensembles"])
    md_path = out / "controller-design.md"
    md_path.write_text("\n".join(lines))
    return [md_path, csv_path]


def _ensemble_lines(ensembles) -> list[str]:
    """The exchange ensembles of :func:`run_study`, as Markdown lines."""
    lines = [
        "A single run's peak-to-peak is the extreme of the relays' limit cycle, whose",
        f"phase a microkelvin moves: over {EXCHANGE_ENSEMBLE} nominal cooldowns whose",
        f"hot-shutdown peak temperatures lie {EXCHANGE_NUDGE_K * 1e6:g} uK apart (in process,",
        "`simulate(..., scheme=...)`, which the FMU master equals in both schemes), the",
        "Gauss-Seidel run alone spans the range below. The schemes are compared on the",
        "ensemble: the design is kept when Jacobi's median and 90th percentile are within",
        f"{100 * (EXCHANGE_MARGIN - 1):.0f} % of Gauss-Seidel's (the worst, one start's "
        "extreme, is shown beside",
        "them); the admissible designs are tried in score order.",
        "",
        "| design score rank | scheme | best % | median % | 90th percentile % | worst % |",
        "|---|---|---|---|---|---|",
    ]
    for rank, (_, e) in enumerate(ensembles, 1):
        for scheme in ("gauss-seidel", "jacobi"):
            r = e[scheme]
            lines.append(f"| {rank} | {scheme} | {min(r['pct']):.2f} | {r['median_pct']:.2f} | "
                         f"{r['p90_pct']:.2f} | {r['worst_pct']:.2f} |")
        lines.append(f"| {rank} | Jacobi vs Gauss-Seidel | | "
                     f"{100 * (e['median_ratio'] - 1):+.1f} % | "
                     f"{100 * (e['p90_ratio'] - 1):+.1f} % | "
                     f"{100 * (e['worst_ratio'] - 1):+.1f} % "
                     f"({'kept' if e['within'] else 'not kept'}) |")
    return [*lines, ""]


def main(argv=None) -> int:
    """Command-line entry point; exit status 1 if the preset is not the study's best."""
    parser = argparse.ArgumentParser(
        prog="python -m orchestration.analysis.design",
        description="Design study of the robust controller: relay band from the relay budget, "
                    "integral gain structure and rate on a design set of the paper's study.",
        epilog="exit status: 0 the preset is the study's best, 1 it is not (update "
               "ROBUST_DESIGN), 2 bad arguments")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    parser.add_argument("--draws", type=int, default=1,
                        help="variability draws per fault combination (default 1)")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes that score candidates side by side (default 1; "
                             "the results do not depend on it)")
    args = parser.parse_args(argv)
    if args.draws < 1 or args.draws > 100:
        parser.error(f"--draws {args.draws} is outside 1..100")
    if args.workers < 1 or args.workers > 256:
        parser.error(f"--workers {args.workers} is outside 1..256")
    from orchestration.case.folders import refuse_unwritable_out

    # before the study: its candidates take tens of minutes
    refuse_unwritable_out(parser, args.out)
    study = run_study(args.draws, workers=args.workers)
    command = "python -m orchestration.analysis.design" + ("" if args.draws == 1 else
                                                  f" --draws {args.draws}")
    for path in write(study, args.out, command):
        print(path)
    best = study["best"][0]
    if best != study["preset"]:
        print(f"the study's best is {best}, not ROBUST_DESIGN = {study['preset']}: update "
              "turbineshell.core.controller.ROBUST_DESIGN", file=sys.stderr)
        return EXIT_CHANGED
    print(f"ROBUST_DESIGN = {study['preset']} is the study's best")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
