"""Golden reference trajectories, in the way of the Modelica Reference FMUs' ``*_ref.csv``.

Three 300 h cooldowns through the three FMUs (fmpy master, 60 s step), written every
hour to ``tests/golden/<case>_ref.csv``:

    uncontrolled    mode off, no faults (the paper's Figure 2)
    nominal         the default controller, no faults
    stuck_on_7      the default controller, relay 7 stuck closed (the quick start)

Columns (SI, time first): ``time_s``, ``T_zone_1_K`` .. ``T_zone_20_K``, ``T_rotor_K``,
``y_mid_m`` (true mid-span deflection, positive = upward bow; see README Conventions),
``y_est_mid_m`` (the estimator's mid-span station), ``E_heater_J`` and
``relay_operations`` (closings so far, all zones). ``tests/test_golden.py`` reruns the
cases and compares within :data:`TOLERANCES`; a change of the physics, the controller or
the FMU glue then shows as a reviewed diff of these files, not only as moved asserts.

Regenerate (after a change you mean)::

    python -m orchestration.case.golden [--out tests/golden]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from orchestration.case.study import RunConfig, cosimulate
from orchestration.interop.fmus import REPO_ROOT, ensure_built
from turbineshell.core.results import relay_closings
from turbineshell.faults import parse_faults
from turbineshell.fmu.interface import CONTROLLER, ESTIMATOR, PLANT

GOLDEN_DIR = REPO_ROOT / "tests" / "golden"
HOURS, STEP_S, EVERY = 300.0, 60.0, 60  # record every 60 steps = 1 h
CASES = {
    "uncontrolled": dict(mode="off", faults=[]),
    "nominal": dict(mode="full", faults=[]),
    "stuck_on_7": dict(mode="full", faults=["stuck_on:7"]),
}
#: Allowed difference per column family (absolute): far above rounding across BLAS
#: builds (1e-12 relative), far below anything physical; a relay switching one step
#: earlier or later moves temperatures by ~0.1 K and fails it.
TOLERANCES = {"T": 1e-6, "y": 1e-12, "E": 1e-3, "relay_operations": 0}


def columns(result) -> dict[str, np.ndarray]:
    """The golden columns of a co-simulation result, every :data:`EVERY` steps."""
    rows = np.arange(0, result.time_s.size, EVERY)
    cols = {"time_s": result.time_s[rows]}
    for z in range(20):
        cols[PLANT["T_zone"].column(z + 1)] = result.zone_K[..., 0][rows, z]
    cols[PLANT["T_rotor"].column()] = result.rotor_K[..., 0][rows]
    cols[ESTIMATOR["y_mid"].column()] = result.deflection_m[..., 0][rows, -1]
    cols[CONTROLLER["y_est"].column("mid")] = result.deflection_estimate_m[..., 0][rows, -1]
    cols[PLANT["E_heater"].column()] = result.heater_energy_J[..., 0][rows]
    closed = relay_closings(result.heater_command[..., 0])
    cols["relay_operations"] = np.cumsum(closed.sum(axis=1))[rows]
    return cols


def run_case(name: str, fmus=None) -> dict[str, np.ndarray]:
    """Co-simulate golden case ``name`` and return its columns."""
    case = CASES[name]
    config = RunConfig(mode=case["mode"], faults=parse_faults(case["faults"]),
                       duration_s=HOURS * 3600.0, dt_s=STEP_S)
    return columns(cosimulate(fmus or ensure_built(), config))


def tolerance(column: str) -> float:
    """Allowed absolute difference of ``column`` (see :data:`TOLERANCES`)."""
    if column == "time_s":
        return 0.0
    if column == "relay_operations":
        return TOLERANCES["relay_operations"]
    return TOLERANCES[column[0]]


def write(path: Path, cols: dict[str, np.ndarray]) -> None:
    """Write ``cols`` as CSV, time first, values with 17 significant digits."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(cols)
        for row in zip(*(c.tolist() for c in cols.values()), strict=True):
            writer.writerow([v if isinstance(v, int) else repr(float(v)) for v in row])


def read(path: Path) -> dict[str, np.ndarray]:
    """Read a golden CSV back into columns."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.asarray(data[name]) for name in data.dtype.names}


def main(argv=None) -> int:
    """Regenerate the golden files; exit status 0."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.case.golden",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=GOLDEN_DIR)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    fmus = ensure_built(log=print)
    for name in CASES:
        path = args.out / f"{name}_ref.csv"
        write(path, run_case(name, fmus))
        print(path)
    return 0


if __name__ == "__main__":
    from orchestration.process import exit_now

    exit_now(main(sys.argv[1:]))
