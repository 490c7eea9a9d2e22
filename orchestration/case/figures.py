"""Regenerate the committed figures under ``docs/``.

    python -m orchestration.case.figures fig2     # uncontrolled cooldown (paper's Figure 2)
    python -m orchestration.case.figures fig5     # nominal controlled cooldown (Figure 5)
    python -m orchestration.case.figures fig6  # inner loop only vs full, 2 failed (Figure 6)

Figure 2 is computed from the physics core in process (the FMUs run the same
core, which ``tests/test_fmus.py`` checks); Figures 5 and 6 are co-simulated
through the three FMUs by the master, as ``run.py`` does.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from orchestration.case.baseline import uncontrolled_baseline
from orchestration.case.plots import plot_mid_span_comparison, plot_profiles
from orchestration.case.study import RunConfig, cosimulate, summarise
from orchestration.interop.fmus import REPO_ROOT, ensure_built
from turbineshell.core import DeflectionModel, preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import MODE_INNER, MODE_OFF, ControllerParameters
from turbineshell.core.units import COOLDOWN_S
from turbineshell.faults import parse_faults
from turbineshell.files import (
    make_folders,
    probe_folder,
    remove_created_folders,
    replaced_atomically,
)

DOCS = REPO_ROOT / "docs"
#: The files each figure writes into the output folder.
FILES = {"fig2": ("fig2_uncontrolled_cooldown.png",),
         "fig5": ("fig5_controlled_cooldown.png",),
         "fig6": ("fig6_two_failed_heaters.png", "fig6_numbers.json")}


def station_positions(params) -> np.ndarray:
    """Normalised positions of the deflection outputs (zone stations, mid-span)."""
    return DeflectionModel(params).stations_m / params.span_m


def fig2(out_dir: Path = DOCS) -> Path:
    """The uncontrolled cooldown after a hot shutdown, 300 h at 60 s steps."""
    params, profile = preset()
    summary, traj = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                             duration_s=COOLDOWN_S, dt_s=60.0, record_every=10)
    peak = float(summary.abs_max_m[0])
    ppk = 100.0 * summary.peak_to_peak(peak)[0]
    return plot_profiles(
        traj, params.node_positions_m / params.span_m, station_positions(params), peak,
        (0, 37, 117, 298), Path(out_dir) / FILES["fig2"][0],
        f"Uncontrolled cooldown (heaters off): peak {peak * 1e3:.3f} mm, "
        f"mid-span peak-to-peak {ppk:.1f} %",
    )


def fig5(out_dir: Path = DOCS) -> Path:
    """The nominal controlled cooldown through the FMUs (markers at 0, 37, 117 h)."""
    config = RunConfig()
    fmus = ensure_built()
    base = uncontrolled_baseline(config.dt_s, config.duration_s)
    result = cosimulate(fmus, config)
    params, _ = preset()
    peak = base.peak_m
    ppk = 100.0 * float(result.peak_to_peak_m()[0]) / peak
    return plot_profiles(
        result, params.node_positions_m / params.span_m,
        station_positions(params), peak, (0, 37, 117),
        Path(out_dir) / FILES["fig5"][0],
        f"Controlled cooldown (robust controller, hold 300 °C): mid-span peak-to-peak "
        f"{ppk:.1f} %",
    )


def matching_inner_offset(hold_from_h: float = 150.0) -> float:
    """Inner-loop offset [K] that makes the nominal inner-only hold equal the full loop's.

    The paper compares the two controllers "with a fixed temperature differential
    offset added to make the nominal responses equivalent": the offset is found
    by bisection so that the mean mid-span deflection after ``hold_from_h`` of
    the nominal inner-only run equals that of the nominal full run (in process;
    the FMUs run the same core).
    """
    params, profile = preset()
    record = 60

    def hold_mean(cp):
        _, traj = simulate(params, profile, cp, record_every=record)
        return traj.deflection_m[int(hold_from_h * 60 / record):, -1, 0].mean()

    target = hold_mean(ControllerParameters())  # the paper's cascade (its figure 6)
    lo, hi = -8.0, 2.0
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        if hold_mean(ControllerParameters(mode=MODE_INNER, inner_offset_K=mid)) > target:
            hi = mid
        else:
            lo = mid
    return round(0.5 * (lo + hi), 2)


def fig6(out_dir: Path = DOCS) -> Path:
    """Two failed middle lower heaters (zones 15, 16): the paper's inner loop only, the
    paper's cascade and the robust cascade."""
    fmus = ensure_built()
    offset = matching_inner_offset()
    faults = parse_faults(["failed:15,16"])
    cases = {
        f"paper's inner loop only (offset {offset:g} K), zones 15, 16 failed":
            RunConfig(faults=faults, mode="inner", inner_offset_K=offset,
                      controller_name="paper"),
        "paper's cascade (K = 50 I K/mm), zones 15, 16 failed":
            RunConfig(faults=faults, controller_name="paper"),
        "robust cascade, zones 15, 16 failed": RunConfig(faults=faults),
        "robust cascade, no faults": RunConfig(),
    }
    base = uncontrolled_baseline(60.0, COOLDOWN_S)
    peak = base.peak_m
    series, numbers = {}, {"inner_offset_K": offset}
    for label, config in cases.items():
        result = cosimulate(fmus, config)
        mid = result.deflection_m[:, -1, 0]
        series[label] = (result.time_s, mid)
        numbers[label] = summarise(result, config, peak, base.ppk_m)
    series["uncontrolled, no faults"] = (base.time_s, base.mid_m)
    with replaced_atomically(Path(out_dir) / FILES["fig6"][1]) as tmp:
        tmp.write_text(json.dumps(numbers, indent=2) + "\n")
    return plot_mid_span_comparison(series, peak, Path(out_dir) / FILES["fig6"][0],
                                    "Failed heaters 15 and 16 (lower half, mid-span)")


FIGURES = {"fig2": fig2, "fig5": fig5, "fig6": fig6}


def _folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is empty: give a folder (e.g. docs)")
    return Path(text)


def main(argv=None) -> int:
    """Command-line entry point: draw the named figures into docs/."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.case.figures",
                                     description=__doc__.splitlines()[0])
    # no argparse `choices` here: Python 3.11 checks an empty `nargs="*"` list against
    # them and refuses the documented default (all figures)
    parser.add_argument("names", nargs="*", metavar="{" + ",".join(FIGURES) + "}",
                        help="figures to draw (default: all)")
    parser.add_argument("--out", type=_folder, default=DOCS, help="output folder")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in FIGURES]
    if unknown:
        parser.error(f"unknown figure {unknown[0]!r}: valid figures are {', '.join(FIGURES)}")
    try:  # before any figure is computed (Figures 5 and 6 take minutes)
        created = make_folders(args.out)
        try:
            probe_folder(args.out, max((n for f in FILES.values() for n in f), key=len))
        except OSError:
            remove_created_folders(created)
            raise
    except OSError as err:
        parser.error(f"--out {args.out}: cannot write there: {err.strerror or err}")
    for name in args.names or FIGURES:
        print(FIGURES[name](args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
