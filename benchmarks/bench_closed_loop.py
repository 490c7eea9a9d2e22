"""Wall time of a 300 h closed-loop cooldown through the three FMUs (issue target: <= 3.5 s).

60 s communication step (18 000 steps), full cascade, no faults, no files or
figures: exactly what ``run.py`` co-simulates, without the baseline. For
comparison, the same loop in process on the core.

    python benchmarks/bench_closed_loop.py [--repeats 3] [--hours 300] [--controller robust]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from orchestration.case.study import RunConfig, cosimulate
from orchestration.interop.fmus import ensure_built
from turbineshell.core import preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import controller_preset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--hours", type=float, default=300.0)
    parser.add_argument("--controller", choices=("robust", "paper"), default="robust")
    args = parser.parse_args()
    fmus = ensure_built()
    config = RunConfig(duration_s=args.hours * 3600.0, controller_name=args.controller)
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        cosimulate(fmus, config)
        runs.append(time.perf_counter() - t0)
    steps = int(config.duration_s / config.dt_s)
    print(f"FMU co-simulation, controller {args.controller}, {args.hours:g} h at 60 s "
          f"({steps} steps, 3 FMUs): "
          f"best {min(runs):.2f} s, median {np.median(runs):.2f} s "
          f"({1e6 * min(runs) / steps:.0f} us/step)")
    params, profile = preset()
    t0 = time.perf_counter()
    simulate(params, profile, controller_preset(args.controller), duration_s=config.duration_s)
    print(f"in-process core loop, same case: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
