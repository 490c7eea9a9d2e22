"""Throughput and memory of the fault-tolerance campaign (issue target: >= 240 cooldowns/s).

Runs ``campaigns/k1-4.toml`` (all 6,195 combinations of 1-4 failed heaters, one
variability draw each, 300 h at 60 s) into a fresh folder and reports:
simulated cooldowns per second, peak memory (max RSS of this process and, with
Dask, of the workers as seen by the OS), the floating-point rate of the plant
stepping next to numpy's dense matmul rate measured in the same run, and the
speed-up over running the same scenarios one by one through the FMUs (from a
timed FMU co-simulation of one scenario).

    python benchmarks/bench_campaign.py [--scheduler none|local] [--hours 300] [--chunk-size N]
                                        [--controller robust|paper]
                                        [--json docs/benchmarks/campaign_robust.json]

``--json`` keeps every figure printed, with the machine and the command
(:meth:`orchestration.case.bench_numbers.Run.write`); docs/benchmarks.md quotes
them from that file (``python -m orchestration.case.docs_numbers``).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from orchestration.campaign import execute, load_campaign
from orchestration.case.bench_numbers import Run
from orchestration.case.study import RunConfig, cosimulate
from orchestration.interop.fmus import REPO_ROOT, ensure_built


def dense_matmul_rate(n: int = 1000, repeats: int = 5) -> float:
    """numpy's dense matmul rate of this machine, all BLAS threads [flop/s]."""
    a = np.random.default_rng(0).random((n, n))
    a @ a
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ a
    return 2.0 * n**3 * repeats / (time.perf_counter() - t0)


def flops_per_scenario_step(controller: str = "robust") -> float:
    """Floating-point operations of the products a scenario-step costs in the compiled
    engine: the plant step ``[Phi | gamma] [T; 1]`` and the outer-loop/deflection map on
    the node differentials (the heater columns, added only for heaters that are on, and
    the elementwise controller work are left out)."""
    from turbineshell.core import ShellParameters, ThermalModel
    from turbineshell.core.closed_loop import OutputMap
    from turbineshell.core.controller import controller_preset
    from turbineshell.core.deflection import DeflectionModel

    p = ShellParameters()
    model = ThermalModel(p)
    nt = model.layout.n_temperatures
    defl = DeflectionModel(p)
    out = OutputMap(defl, defl.zone_estimate_map(p.n_zones_per_half),
                     controller_preset(controller), model.layout)
    return 2.0 * (nt * (nt + 1) + out.matrix.size)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheduler", default="none")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--hours", type=float, default=300.0)
    parser.add_argument("--controller", choices=("robust", "paper"), default="robust")
    parser.add_argument("--chunk-size", type=int, default=None,
                        help="scenarios per chunk (default: an equal share per worker)")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="also write the figures, the machine and the command to FILE "
                             "(atomically)")
    args = parser.parse_args()
    bench_run = Run()
    campaign = load_campaign(REPO_ROOT / "campaigns" / "k1-4.toml", controller=args.controller)
    if args.hours != 300.0:
        from dataclasses import replace

        campaign = replace(campaign, duration_s=args.hours * 3600.0)
    if args.chunk_size is None:
        shares = args.workers if args.scheduler != "none" else 1
        args.chunk_size = -(-campaign.n_scenarios // shares)
    out = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    matmul = dense_matmul_rate()
    t0 = time.perf_counter()
    execute(campaign, out, chunk_size=args.chunk_size, scheduler=args.scheduler,
            workers=args.workers, progress=False, log=None)
    elapsed = time.perf_counter() - t0
    n = campaign.n_scenarios
    steps = campaign.duration_s / campaign.dt_s
    flops = flops_per_scenario_step(args.controller) * n * steps
    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rss_children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    fmus = ensure_built()
    t1 = time.perf_counter()
    cosimulate(fmus, RunConfig(duration_s=campaign.duration_s,
                               controller_name=args.controller))
    per_fmu_run = time.perf_counter() - t1
    rate, fmu_all = n / elapsed, n * per_fmu_run
    print(f"{n} cooldowns of {campaign.duration_s / 3600:g} h, controller {args.controller}, "
          f"in {elapsed:.1f} s (scheduler {args.scheduler}): {rate:.0f} cooldowns/s")
    print(f"peak memory: this process {rss_self:.0f} MB, largest child {rss_children:.0f} MB")
    print(f"batch products {flops / elapsed / 1e9:.1f} GFLOP/s over the whole run "
          f"({flops:.3g} flop); numpy dense matmul (1000^3, all threads) "
          f"{matmul / 1e9:.1f} GFLOP/s, at which those flops alone take "
          f"{flops / matmul:.1f} s")
    print(f"one FMU co-simulation: {per_fmu_run:.2f} s -> the same {n} scenarios one by one "
          f"through the FMUs ~{fmu_all:.0f} s, speed-up x{fmu_all / elapsed:.0f}")
    if args.json is not None:
        bench_run.write(args.json, {
            "benchmark": "campaign", "campaign": "campaigns/k1-4.toml",
            "controller": args.controller, "scheduler": args.scheduler,
            "workers": args.workers if args.scheduler != "none" else 1,
            "chunk_size": args.chunk_size, "scenarios": n,
            "hours": campaign.duration_s / 3600, "dt_s": campaign.dt_s,
            "elapsed_s": elapsed, "cooldowns_per_s": rate,
            "peak_rss_self_mb": rss_self, "peak_rss_children_mb": rss_children,
            "batch_flop": flops, "batch_gflop_per_s": flops / elapsed / 1e9,
            "matmul_gflop_per_s": matmul / 1e9, "flop_at_matmul_rate_s": flops / matmul,
            "fmu_run_s": per_fmu_run, "fmu_all_scenarios_s": fmu_all,
            "speedup_over_fmus": fmu_all / elapsed})
    shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
