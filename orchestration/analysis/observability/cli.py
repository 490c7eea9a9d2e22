"""The command ``python -m orchestration.analysis.observability``
(``turbineshell-observability``): the study, then its page."""

from __future__ import annotations

import argparse
from pathlib import Path

from .maths import Q_K, R_K, SAMPLE_PERIOD_S
from .report import write
from .study import BOUND_K, DRAWS, DURATION_S, run_study

EXIT_OK, EXIT_USAGE = 0, 2


def main(argv=None) -> int:
    """Command-line entry point; exit status 0, 2 on bad arguments."""
    parser = argparse.ArgumentParser(
        prog="python -m orchestration.analysis.observability",
        description="Controllability and observability of the linear plant: Gramians, "
                    "zone authority over the mid-span deflection, minimal thermocouple set.",
        epilog="exit status: 0 done, 2 bad arguments")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder")
    parser.add_argument("--bound-K", type=float, default=BOUND_K,
                        help=f"bound on the worst zone-temperature error [K] (default {BOUND_K})")
    parser.add_argument("--q-K", type=float, default=Q_K,
                        help=f"observer process noise per sample [K] (default {Q_K})")
    parser.add_argument("--r-K", type=float, default=R_K,
                        help=f"thermocouple noise [K] (default {R_K})")
    parser.add_argument("--sample-period-s", type=float, default=SAMPLE_PERIOD_S,
                        help=f"observer sample period [s] (default {SAMPLE_PERIOD_S:g}; "
                             "must divide 300 h)")
    parser.add_argument("--draws", type=int, default=DRAWS,
                        help=f"variability draws of criterion B, 0 to skip (default {DRAWS})")
    args = parser.parse_args(argv)
    for name, value, lo, hi in (("--bound-K", args.bound_K, 1e-6, 1e3),
                                ("--q-K", args.q_K, 1e-6, 1e2), ("--r-K", args.r_K, 1e-6, 1e2),
                                ("--sample-period-s", args.sample_period_s, 1.0, 3600.0)):
        if not (lo <= value <= hi):
            parser.error(f"{name} {value} is outside {lo:g}..{hi:g}")
    if not 0 <= args.draws <= 100:
        parser.error(f"--draws {args.draws} is outside 0..100")
    if abs(DURATION_S / args.sample_period_s - round(DURATION_S / args.sample_period_s)) > 1e-9:
        parser.error(f"--sample-period-s {args.sample_period_s} does not divide 300 h")
    from orchestration.case.folders import refuse_unwritable_out

    refuse_unwritable_out(parser, args.out)
    study = run_study(args.q_K, args.r_K, args.sample_period_s, args.bound_K, args.draws)
    defaults = {"--bound-K": (args.bound_K, BOUND_K), "--q-K": (args.q_K, Q_K),
                "--r-K": (args.r_K, R_K), "--sample-period-s": (args.sample_period_s,
                                                                SAMPLE_PERIOD_S),
                "--draws": (args.draws, DRAWS)}
    command = "python -m orchestration.analysis.observability" + "".join(
        f" {k} {v:g}" for k, (v, d) in defaults.items() if v != d)
    if args.out != Path("docs"):
        command += f" --out {args.out}"
    for path in write(study, args.out, command):
        print(path)
    print(f"wall time {study['wall_s']:.0f} s")
    return EXIT_OK
