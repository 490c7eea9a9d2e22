"""Regenerate the committed figures under ``docs/``.

    python -m orchestration.figures fig2     # uncontrolled cooldown (paper's Figure 2)

Each figure is computed from the physics core in process (the FMUs run the
same core; ``tests/test_fmus.py`` checks that they reproduce it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from orchestration.fmus import REPO_ROOT
from orchestration.plots import plot_profiles
from turbineshell.core import DeflectionModel, preset
from turbineshell.core.closed_loop import simulate
from turbineshell.core.controller import MODE_OFF, ControllerParameters

DOCS = REPO_ROOT / "docs"


def station_positions(params) -> np.ndarray:
    """Normalised positions of the deflection outputs (zone stations, mid-span)."""
    return DeflectionModel(params).stations_m / params.span_m


def fig2(out_dir: Path = DOCS) -> Path:
    """The uncontrolled cooldown after a hot shutdown, 300 h at 60 s steps."""
    params, profile = preset()
    summary, traj = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                             duration_s=300 * 3600.0, dt_s=60.0, record_every=10)
    peak = float(summary.abs_max_m[0])
    ppk = 100.0 * summary.peak_to_peak(peak)[0]
    return plot_profiles(
        traj, params.node_positions_m / params.span_m, station_positions(params), peak,
        (0, 37, 117, 298), Path(out_dir) / "fig2_uncontrolled_cooldown.png",
        f"Uncontrolled cooldown (heaters off): peak {peak * 1e3:.3f} mm, "
        f"mid-span peak-to-peak {ppk:.1f} %",
    )


FIGURES = {"fig2": fig2}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m orchestration.figures",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", choices=list(FIGURES),
                        help="figures to draw (default: all)")
    parser.add_argument("--out", type=Path, default=DOCS, help="output folder")
    args = parser.parse_args(argv)
    for name in args.names or FIGURES:
        print(FIGURES[name](args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
