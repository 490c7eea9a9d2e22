"""Wall time of a 300 h closed-loop cooldown through the three FMUs (issue target: <= 3.5 s).

60 s communication step (18 000 steps), full cascade, no faults, no files or
figures: exactly what ``run.py`` co-simulates, without the baseline. For
comparison, the same loop in process on the core.

    python benchmarks/bench_closed_loop.py [--repeats 5] [--hours 300] [--controller robust]
                                           [--json docs/benchmarks/closed_loop_robust.json]

``--json`` keeps every figure printed, with the machine and the command
(:meth:`orchestration.case.bench_numbers.Run.write`); docs/benchmarks.md quotes
them from that file (``python -m orchestration.case.docs_numbers``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from orchestration.case.bench_numbers import Run
from orchestration.case.study import RunConfig, cosimulate
from orchestration.interop.fmus import ensure_built
from turbineshell.core import preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import controller_preset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--hours", type=float, default=300.0)
    parser.add_argument("--controller", choices=("robust", "paper"), default="robust")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="also write the figures, the machine and the command to FILE "
                             "(atomically)")
    args = parser.parse_args()
    bench_run = Run()
    fmus = ensure_built()
    config = RunConfig(duration_s=args.hours * 3600.0, controller_name=args.controller)
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        cosimulate(fmus, config)
        runs.append(time.perf_counter() - t0)
    steps = int(config.duration_s / config.dt_s)
    best, median = min(runs), float(np.median(runs))
    print(f"FMU co-simulation, controller {args.controller}, {args.hours:g} h at 60 s "
          f"({steps} steps, 3 FMUs): "
          f"best {best:.2f} s, median {median:.2f} s "
          f"({1e6 * best / steps:.0f} us/step)")
    params, profile = preset()
    t0 = time.perf_counter()
    simulate(params, profile, controller_preset(args.controller), duration_s=config.duration_s)
    in_process = time.perf_counter() - t0
    print(f"in-process core loop, same case: {in_process:.2f} s")
    if args.json is not None:
        bench_run.write(args.json, {
            "benchmark": "closed_loop", "controller": args.controller, "hours": args.hours,
            "dt_s": config.dt_s, "steps": steps, "repeats": args.repeats, "runs_s": runs,
            "best_s": best, "median_s": median, "us_per_step": 1e6 * best / steps,
            "in_process_s": in_process})


if __name__ == "__main__":
    main()
