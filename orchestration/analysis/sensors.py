"""The thermocouple check's jump thresholds, and its false alarms, from the studies.

``python -m orchestration.analysis.sensors thresholds [--draws 200] [--check]``
    runs, with the ``robust`` controller and its check measuring but flagging nothing
    (thresholds out of reach), the nominal cooldown under the campaign's component
    variability (``--draws`` draws of the nominal row) and the heater and plant fault
    rows of ``campaigns/paper.toml`` that a single zone or pair can carry (one failed
    heater, one relay stuck closed, two air gaps, lower losses x6 and x7, read from
    that file, under variability draw 1); takes each thermocouple's largest change of its residual
    between two samples over all of them, and gives ``MARGIN`` times it, rounded up to
    0.1 K, as its jump threshold; and the largest relaxed-blanket mismatch of any zone
    over all of them, ``MARGIN`` times it rounded up to 0.1 K, as the relaxed-blanket
    test's threshold. ``--check`` exits 1 if
    :data:`turbineshell.core.controller.ROBUST_JUMP_THRESHOLDS_K` or
    :data:`~turbineshell.core.controller.designs.ROBUST_BLANKET_CHECK_K` differs.

``python -m orchestration.analysis.sensors false-alarms [--draws 1000] [--seed S] [--kernel]
[--noise K --resolution K]``
    counts the thermocouples the robust controller flags in nominal cooldowns under
    variability draws it was *not* tuned on (another seed): the false-alarm rate; with
    ``--kernel`` the same draws through the compiled kernel, the flags and the latched
    heater faults only (minutes instead of most of an hour; the kernel keeps no
    residual jumps or mismatches, so no margins).

``python -m orchestration.analysis.sensors observer [--q 0 0.001 0.003]``
    runs the rows of ``campaigns/sensors.toml`` through the compiled kernel with the
    robust controller's observer at several disturbance noises, for the choice of
    :data:`turbineshell.core.controller.ROBUST_OBSERVER_DISTURBANCE_K`.

``python -m orchestration.analysis.sensors supervisor``
    runs :data:`SUPERVISOR_CASES` (insulation lost mid-run, thermocouples drifting
    together, blanket thermocouples biased together) on the nominal plant through the
    compiled kernel with the robust controller's supervisor and without it: the
    peak-to-peak of each, and when the supervisor had the shares learnt anew and
    latched its safe mode.

The first two use the in-process loop (:func:`turbineshell.core.closed_loop.simulate`), the
same code the controller FMU runs.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from orchestration.campaign.definition import CampaignError, load_campaign
from orchestration.interop.fmus import REPO_ROOT
from turbineshell.core import preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import ROBUST_JUMP_THRESHOLDS_K, controller_preset
from turbineshell.core.controller.designs import ROBUST_BLANKET_CHECK_K
from turbineshell.core.sensors import SensorNoise
from turbineshell.scenarios import (
    NOMINAL_ROW,
    all_combinations,
    noise_seed,
    scenario,
    scenario_key,
    variability,
)

#: Threshold = MARGIN x the largest residual jump seen (rounded up to 0.1 K).
MARGIN = 1.5
#: The campaign's seed (campaigns/paper.toml).
SEED = 20160101
#: Another seed, for draws the thresholds were not chosen on.
HELD_OUT_SEED = 20261215
BATCH = 100
#: The campaign whose plant-fault rows the thresholds must also clear, and those rows.
PAPER_CAMPAIGN = REPO_ROOT / "campaigns" / "paper.toml"
FAULT_ROWS = ("1 failed", "1 stuck on", "2 air gaps", "lower losses x6", "lower losses x7")


def _measuring():
    """The robust controller with its check measuring and flagging nothing."""
    off = (1000.0,) * 20
    return controller_preset("robust", residual_threshold_K=off, jump_threshold_K=off,
                             blanket_check_K=1000.0)


def nominal_runs(draws: int, seed: int = SEED, controller=None):
    """The summaries of nominal cooldowns under variability draws ``1..draws`` of the
    nominal row of a study seeded ``seed``, in batches."""
    params, profile = preset()
    cp = controller or controller_preset("robust")
    key = scenario_key(NOMINAL_ROW, 0)
    for start in range(1, draws + 1, BATCH):
        conditions = [variability(seed, d, params.n_zones, key=key)
                      for d in range(start, min(start + BATCH, draws + 1))]
        yield simulate(params, profile, cp, conditions)[0]


def fault_runs(controller):
    """``(row, summary)`` of every combination of the :data:`FAULT_ROWS` of
    :data:`PAPER_CAMPAIGN` under draw 1."""
    params, profile = preset()
    for row in load_campaign(PAPER_CAMPAIGN, rows=list(FAULT_ROWS)).rows:
        combos = all_combinations(row)
        conds, overrides = zip(*(scenario(row, c, variability(
            SEED, 1, params.n_zones, key=scenario_key(row, i))) for i, c in enumerate(combos)),
            strict=True)
        summary, _ = simulate(params, profile, controller, list(conds),
                              input_override=np.array(overrides).T)
        yield row, summary


def thresholds_from(jump_max_K: np.ndarray, margin: float = MARGIN) -> tuple[float, ...]:
    """Per-zone thresholds [K]: ``margin`` x the largest jump of any zone of the same
    half, rounded up to 0.1 K. Per half, because what makes the largest jumps (a heater
    switching against an air gap the model does not know) can happen at any zone of a
    half; the studies saw it at some zones only (zones 1 and 10 reach 0.25 K, their
    neighbours 0.9 K)."""
    worst = jump_max_K.max(axis=1)
    n = len(worst) // 2
    halves = np.repeat([worst[:n].max(), worst[n:].max()], n)
    return tuple(math.ceil(round(margin * w * 10.0, 6)) / 10.0 for w in halves)


def blanket_threshold_from(mismatch_max_K: np.ndarray, margin: float = MARGIN) -> float:
    """The relaxed-blanket test's threshold [K]: ``margin`` x the largest mismatch of any
    zone, rounded up to 0.1 K (one value: what sets it, a blanket's loss share moving
    under component variability, can happen at any zone)."""
    return math.ceil(round(margin * float(np.max(mismatch_max_K)) * 10.0, 6)) / 10.0


def _thresholds(args) -> int:
    start = time.perf_counter()
    cp = _measuring()
    runs = list(nominal_runs(args.draws, controller=cp))
    jumps = [s.jump_max_K for s in runs]
    mismatches = {"nominal": max(float(s.mismatch_max_K.max()) for s in runs)}
    nominal = np.concatenate(jumps, axis=1).max(axis=1)
    levels = {"nominal": np.concatenate([s.residual_max_K for s in runs], axis=1).max()}
    print(f"nominal study: {args.draws} variability draws (seed {SEED})")
    by_row = {}
    for row, summary in fault_runs(cp):
        by_row[row.name] = summary.jump_max_K.max(axis=1)
        levels[row.name] = summary.residual_max_K.max()
        mismatches[row.name] = float(summary.mismatch_max_K.max())
        jumps.append(summary.jump_max_K)
    found = thresholds_from(np.concatenate(jumps, axis=1))
    blanket = blanket_threshold_from(np.array(list(mismatches.values())))
    print(f"and the fault rows {', '.join(by_row)} (draw 1): "
          f"{time.perf_counter() - start:.1f} s")
    names = ["nominal"] + list(by_row)
    print("largest residual jump between two samples [K], per zone:")
    print("zone " + " ".join(f"{n[:14]:>14s}" for n in names) + "  threshold  in the design")
    for z in range(20):
        cells = [nominal[z]] + [by_row[n][z] for n in by_row]
        print(f"{z + 1:4d} " + " ".join(f"{c:14.3f}" for c in cells)
              + f"  {found[z]:9.1f}  {ROBUST_JUMP_THRESHOLDS_K[z]:13.1f}")
    print("largest |residual| of any thermocouple [K] (what a level test would face): "
          + ", ".join(f"{name} {value:.2f}" for name, value in levels.items()))
    print("largest relaxed-blanket mismatch of any zone [K]: "
          + ", ".join(f"{name} {value:.3f}" for name, value in mismatches.items()))
    print(f"ROBUST_JUMP_THRESHOLDS_K = {found!r}")
    print(f"ROBUST_BLANKET_CHECK_K = {blanket!r}")
    status = 0
    if args.check and tuple(found) != tuple(ROBUST_JUMP_THRESHOLDS_K):
        print("the robust design's jump thresholds differ from the study's", file=sys.stderr)
        status = 1
    if args.check and blanket != ROBUST_BLANKET_CHECK_K:
        print("the robust design's relaxed-blanket threshold differs from the study's",
              file=sys.stderr)
        status = 1
    return status


def _false_alarms_kernel(args) -> int:
    from turbineshell.batch import simulate_batch

    start = time.perf_counter()
    params, profile = preset()
    cp = controller_preset("robust", params, transmitter_noise_K=args.noise,
                           transmitter_resolution_K=args.resolution)
    key = scenario_key(NOMINAL_ROW, 0)
    flagged = latched = 0
    for first in range(1, args.draws + 1, BATCH):
        draws = range(first, min(first + BATCH, args.draws + 1))
        conditions = [variability(args.seed, d, params.n_zones, key=key) for d in draws]
        noise = SensorNoise(args.noise, args.resolution,
                            seeds=[noise_seed(args.seed, key, d) for d in draws])
        summary, _ = simulate_batch(params, profile, cp, conditions, noise=noise)
        flagged += int(np.isfinite(summary.sensor_time_s).sum())
        latched += int((summary.fault_kind != 0).sum())
    transmitters = (f", noise {args.noise:g} K, resolution {args.resolution:g} K"
                    if args.noise or args.resolution else "")
    print(f"held-out nominal study through the kernel: {args.draws} variability draws "
          f"(seed {args.seed}{transmitters}), {time.perf_counter() - start:.1f} s")
    print(f"false alarms: {flagged} thermocouples flagged, {latched} heater faults latched")
    return 0


def _false_alarms(args) -> int:
    if args.kernel:
        return _false_alarms_kernel(args)
    if args.noise or args.resolution:
        raise SystemExit("false-alarms: --noise and --resolution need --kernel")
    start = time.perf_counter()
    summaries = list(nominal_runs(args.draws, seed=args.seed))
    flagged = ~np.isnan(np.concatenate([s.sensor_time_s for s in summaries], axis=1))
    jump_max = np.concatenate([s.jump_max_K for s in summaries], axis=1)
    margin = (np.asarray(ROBUST_JUMP_THRESHOLDS_K)[:, None] - jump_max).min()
    mismatch = max(float(s.mismatch_max_K.max()) for s in summaries)
    print(f"held-out nominal study: {args.draws} variability draws (seed {args.seed}), "
          f"{time.perf_counter() - start:.1f} s")
    print(f"false alarms: {int(flagged.sum())} thermocouples in "
          f"{int(flagged.any(axis=0).sum())} of {args.draws} runs; smallest margin "
          f"threshold - largest jump = {margin:.3f} K; largest relaxed-blanket mismatch "
          f"{mismatch:.3f} K against its threshold {ROBUST_BLANKET_CHECK_K:g} K")
    return 0


def _observer(args) -> int:
    """The thermocouple rows of a campaign file through the compiled kernel, for several
    disturbance noises of the robust controller's observer: worst and median %."""
    from orchestration.campaign.definition import groups, plan, resolve
    from orchestration.case.baseline import uncontrolled_baseline
    from turbineshell.batch import simulate_batch
    from turbineshell.scenarios import run_batch

    campaign = load_campaign(args.campaign)
    params, profile = campaign.plant()
    peak = uncontrolled_baseline(campaign.dt_s, campaign.duration_s).peak_m
    segments = groups(campaign)
    scenarios = [s for chunk in plan(campaign, campaign.n_scenarios)  # one chunk a group
                 for s in resolve(segments[chunk.group], chunk.start, chunk.stop)]
    rows = list(dict.fromkeys(row.name for row, _, _ in scenarios))
    print(f"{args.campaign}: {len(scenarios)} scenarios; peak-to-peak worst / median [%]")
    print("row".ljust(22) + "".join(f"  q_d = {q:<12g}" for q in args.q))
    table = {}
    for q in args.q:
        start = time.perf_counter()
        cp = controller_preset("robust", params, observer_disturbance_K=q)
        m = run_batch(params, profile, cp, scenarios, campaign.seed, campaign.duration_s,
                      campaign.dt_s, engine=simulate_batch)
        ppk = 100.0 * (m["mid_max_m"] - m["mid_min_m"]) / peak
        for name in rows:
            mine = ppk[[row.name == name for row, _, _ in scenarios]]
            table.setdefault(name, []).append(f"{mine.max():7.1f} / {np.median(mine):5.1f}")
        print(f"  (q_d = {q:g}: {time.perf_counter() - start:.0f} s, "
              f"{int(m['tc_false_alarms'].sum())} false alarms)", file=sys.stderr)
    for name in rows:
        print(name.ljust(22) + "".join(f"  {cell:<17s}" for cell in table[name]))
    return 0


#: The supervisor study's cases (``supervisor``): insulation lost mid-run, one half or
#: both, and several thermocouples drifting together, which it must leave to the
#: single-fault attribution; several blanket thermocouples biased at once.
SUPERVISOR_CASES = (
    "loss_lower:7@50h", "loss_upper:7@50h", "loss_lower:6@50h", "loss_lower:7@10h",
    "loss_lower:7@100h", "loss_lower:7@50h loss_upper:7@52h",
    "loss_lower:7@50h loss_upper:7@80h", "tc_drift:15,16,17:0.1@5h",
    "tc_drift:3,4,5:0.5@5h", "tc_drift:15,16,17:1@5h", "tc_drift:15,16,17:-1@5h",
    "tc_drift:12,13,14,15:1@5h", "tc_drift:15,16,17:5@5h", "tc_drift:15,16,17:-5@5h",
    "btc_bias:3,4,5:-30@20h", "btc_bias:3,4,5:-30@20h btc_bias:13,14,15:-30@24h",
)


def _supervisor(args) -> int:
    """:data:`SUPERVISOR_CASES` on the nominal plant through the compiled kernel, with the
    robust controller's supervisor and without it (``supervisor_zones`` 0)."""
    from orchestration.case.baseline import uncontrolled_baseline
    from turbineshell.batch import simulate_batch
    from turbineshell.core import PlantConditions
    from turbineshell.faults import compile_schedule, parse_faults

    start = time.perf_counter()
    params, profile = preset()
    peak = uncontrolled_baseline(60.0, 300 * 3600.0).peak_m
    schedules = [compile_schedule(parse_faults(c.split()), 60.0) for c in SUPERVISOR_CASES]
    plants = [PlantConditions(n_zones=params.n_zones)] * len(schedules)
    runs = {}
    for label, zones in (("none", 0), ("supervisor", None)):
        cp = controller_preset("robust", params, **(
            {} if zones is None else {"supervisor_zones": zones}))
        runs[label], _ = simulate_batch(params, profile, cp, plants, faults=schedules)
    print(f"the supervisor study: {len(schedules)} cases, nominal plant, robust controller, "
          f"{time.perf_counter() - start:.1f} s; peak-to-peak [%], the supervisor's "
          "relearning and safe mode [h], thermocouples flagged at the end")
    print(f"{'case':48s} {'none %':>8s} {'supervised %':>13s}  relearnt   safe   flagged")
    for r, case in enumerate(SUPERVISOR_CASES):
        cells = [100.0 * (s.mid_max_m[r] - s.mid_min_m[r]) / peak for s in runs.values()]
        s = runs["supervisor"]
        times = [f"{t / 3600.0:8.2f}" if np.isfinite(t) else f"{'—':>8s}"
                 for t in (s.relearnt_time_s[r], s.safe_time_s[r])]
        flagged = ",".join(str(z + 1) for z in np.flatnonzero(np.isfinite(
            s.sensor_time_s[:, r]))) or "—"
        print(f"{case:48s} {cells[0]:8.1f} {cells[1]:13.1f} {times[0]} {times[1]}   "
              f"{flagged}")
    return 0


def main(argv=None) -> int:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.analysis.sensors",
                                     description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    th = sub.add_parser("thresholds", help="the residual thresholds from the nominal study")
    th.add_argument("--draws", type=int, default=200, help="variability draws (default 200)")
    th.add_argument("--check", action="store_true",
                    help="exit 1 if the robust design's thresholds differ")
    fa = sub.add_parser("false-alarms", help="false alarms on held-out variability draws")
    fa.add_argument("--draws", type=int, default=1000, help="draws (default 1000)")
    fa.add_argument("--seed", type=int, default=HELD_OUT_SEED,
                    help=f"seed of the draws (default {HELD_OUT_SEED})")
    fa.add_argument("--kernel", action="store_true",
                    help="run the draws through the compiled kernel (flags only, no margins)")
    fa.add_argument("--noise", type=float, default=0.0, metavar="K",
                    help="thermocouple noise [K] (with --kernel; default 0)")
    fa.add_argument("--resolution", type=float, default=0.0, metavar="K",
                    help="transmitter quantisation step [K] (with --kernel; default 0)")
    ob = sub.add_parser("observer", help="the thermocouple rows for several observer "
                                         "disturbance noises")
    ob.add_argument("--campaign", default="campaigns/sensors.toml")
    ob.add_argument("--q", type=float, nargs="+", default=[0.0, 0.001, 0.003],
                    help="disturbance noises [K per sample] (default 0 0.001 0.003)")
    sub.add_parser("supervisor", help="mid-run insulation losses and thermocouples "
                                      "drifting together, with the supervisor and without")
    args = parser.parse_args(argv)
    if args.command == "supervisor":
        return _supervisor(args)
    if args.command == "observer":
        if any(not 0.0 <= q <= 100.0 for q in args.q):
            parser.error(f"--q {args.q}: each must be in [0, 100] K per sample")
        try:
            return _observer(args)
        except CampaignError as err:
            parser.error(str(err))
    if args.draws < 1:
        parser.error(f"--draws {args.draws} must be >= 1")
    if args.command == "thresholds":
        return _thresholds(args)
    return _false_alarms(args)


if __name__ == "__main__":
    sys.exit(main())
