"""The closed loop as an SSP package and as an OSP-IS configuration, and running both in libcosim.

Sources, in the repository:

- ``systems/osp/OspSystemStructure.xml``: the three FMUs wired as
  :mod:`orchestration.cosim.master` wires them, for libcosim
  (``CosimExecution.from_osp_config_file``); FMU sources relative to the file;
- ``systems/osp/scenarios/*.json``: libcosim scenarios (fault injection);
- ``systems/ssp/SystemStructure.ssd``: the same system as an SSP 1.0 system
  structure, with inline ParameterBindings (see the file's header comment).

Both system files are generated (:func:`osp_text`, :func:`ssd_text`) from the FMUs'
model descriptions and the closed loop's links as :mod:`turbineshell.fmu.interface`
declares them (``model_description``, ``LINKS``), by
``python -m orchestration.interop.interface_tables`` (``--check`` to compare);
``tests/test_ports.py`` fails when a committed file differs.

:func:`build_ssp` packages the SSD and the three built FMUs (``resources/*.fmu``)
into ``TurbineShellClosedLoop.ssp``; :func:`ensure_ssp` does so when the
package is missing or older than the SSD or an FMU, and is called at the end of
:func:`orchestration.interop.fmus.ensure_built`, so ``./build_fmus.sh`` writes
``build/fmus/TurbineShellClosedLoop.ssp``.

:func:`run_osp` and :func:`run_ssp` run the system in libcosim (libcosimpy)
and return the plant's shell temperatures, the plant's heater inputs and the
controller's relay commands at every step, as :class:`LibcosimResult`, laid out
like the master's one-run :class:`~turbineshell.core.closed_loop.Trajectory`, so the
two compare row by row.
libcosim's fixed-step algorithm is Jacobi; ``run_cosimulation(...,
scheme="jacobi")`` reproduces it (``systems/README.md``).

Command line::

    python -m orchestration.interop.ssp build            # write the .ssp next to the FMUs
    python -m orchestration.interop.ssp compare osp   # 300 h, stuck_on:7@50h, libcosim vs masters
    python -m orchestration.interop.ssp compare osp --controller paper   # the paper's controller
    python -m orchestration.interop.ssp scenarios     # systems/osp/scenarios/paper_controller.json
    python -m orchestration.interop.ssp compare ssp      # 300 h, the SSD's parameters
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

from orchestration.interop.fmus import REPO_ROOT, fmu_dir
from orchestration.interop.libcosim import (
    LibcosimError,
    LibcosimResult,
    osp_config_for,
    plant_initial_outputs,
    quiet_libcosim,
    run_osp,
    run_ssp,
)
from orchestration.interop.systems import (
    CHECK_OFF,
    ELEMENTS,
    OSP_CONFIG,
    PAPER_CONTROLLER_SCENARIO,
    SCENARIO_DIR,
    SENSOR_SCENARIOS,
    SSD_CONTROLLER_PARAMETERS,
    SSD_PLANT_PARAMETERS,
    SSD_SOURCE,
    SSP_NAME,
    STUCK_ON_7_SCENARIO,
    SYSTEMS_DIR,
    Connection,
    N,
    by_element,
    check_scenario,
    closed_loop_connections,
    default_fmus,
    generated_systems,
    osp_connections,
    osp_sources,
    osp_text,
    paper_controller_scenario,
    sensor_fault_scenario,
    ssd_sources,
    ssd_text,
)
from turbineshell.core.validation import steps_of
from turbineshell.files import replaced_atomically


# ---------------------------------------------------------------------- SSP packaging
def build_ssp(out_path: Path, fmus: dict[str, Path] | None = None,
              ssd: Path = SSD_SOURCE) -> Path:
    """Package ``ssd`` and the three FMUs into the SSP archive ``out_path``.

    Parameters
    ----------
    out_path : Path
        The ``.ssp`` to write (replaced atomically).
    fmus : dict, optional
        FMU paths (see :func:`by_element`; default the built FMUs).
    ssd : Path
        The system structure, stored as ``SystemStructure.ssd``; each component's
        ``source`` must be ``resources/<FMU file name>``.

    Returns
    -------
    Path
        ``out_path``.
    """
    fmus = by_element(fmus)
    sources = ssd_sources(ssd)
    if set(sources) != set(fmus):
        raise ValueError(f"{ssd} has components {sorted(sources)}, FMUs given for {sorted(fmus)}")
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with replaced_atomically(out_path) as tmp, zipfile.ZipFile(tmp, "w") as zf:
        zf.write(ssd, "SystemStructure.ssd", compress_type=zipfile.ZIP_DEFLATED)
        for element, source in sources.items():
            fmu = Path(fmus[element])
            if source != f"resources/{fmu.name}":
                raise ValueError(f"{ssd}: component {element!r} has source {source!r}, "
                                 f"expected 'resources/{fmu.name}'")
            if not fmu.is_file():
                raise FileNotFoundError(f"FMU {fmu} is missing: run ./build_fmus.sh")
            zf.write(fmu, source, compress_type=zipfile.ZIP_STORED)  # an FMU is a zip already
    return out_path


def ssp_path() -> Path:
    """Where :func:`ensure_ssp` writes the package (next to the built FMUs)."""
    return fmu_dir() / SSP_NAME


def ensure_ssp(fmus: dict[str, Path] | None = None, log=None) -> Path | None:
    """Rebuild the .ssp if it is missing or older than the SSD or one of the FMUs.

    Returns the package path, or None without a source checkout (no SSD).
    """
    if not SSD_SOURCE.is_file():
        return None
    fmus = by_element(fmus)
    out = ssp_path()
    inputs = [SSD_SOURCE, *fmus.values()]
    if out.is_file() and out.stat().st_mtime_ns >= max(p.stat().st_mtime_ns for p in inputs):
        return out
    if log:
        log(f"packaging {out.name} from {SSD_SOURCE.relative_to(REPO_ROOT)} and the FMUs ...")
    return build_ssp(out, fmus)



# ---------------------------------------------------------------------- comparison
def compare(result: LibcosimResult, reference, peak_m: float | None = None) -> dict:
    """How a libcosim run differs from a master run (a one-run
    :class:`~turbineshell.core.closed_loop.Trajectory`) of the same case.

    Returns the number of differing heater inputs and commands, the largest
    shell-temperature difference [K] and, with ``peak_m`` (the uncontrolled
    peak deflection [m]), the mid-span peak-to-peak of both in % of it.
    """
    shell, zone = reference.shell_K[..., 0], reference.zone_K[..., 0]
    if result.shell_K.shape != shell.shape:
        raise ValueError("runs of different lengths")
    n = result.shell_K.shape[0] - 1
    out = {
        "steps": n,
        "plant_input_differences": int((result.plant_input[:n] != reference.heater_on[:n, :, 0])
                                       .sum()),
        "command_differences": int((result.heater_command[:n]
                                    != reference.heater_command[:n, :, 0]).sum()),
        "max_abs_shell_K": float(np.abs(result.shell_K - shell).max()),
        "max_abs_zone_K": float(np.abs(result.zone_K - zone).max()),
    }
    mine, theirs = result.deflection_m()[:, -1], reference.deflection_m[:, -1, 0]
    out["max_abs_midspan_m"] = float(np.abs(mine - theirs).max())
    if peak_m:
        out["midspan_ppk_pct"] = float(100 * (mine.max() - mine.min()) / peak_m)
        out["reference_midspan_ppk_pct"] = float(100 * (theirs.max() - theirs.min()) / peak_m)
    return out


def main(argv=None) -> int:
    """``build`` the .ssp, or ``compare`` a libcosim run with the masters and print the numbers."""
    parser = argparse.ArgumentParser(prog="python -m orchestration.interop.ssp", description=__doc__
                                     .split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("build", help=f"package the SSD and the FMUs into {ssp_path()}")
    sub.add_parser("scenarios", help=f"write {PAPER_CONTROLLER_SCENARIO.name} (the paper's "
                                     "controller for libcosim) and the thermocouple-fault "
                                     "scenarios")
    cmp_ = sub.add_parser("compare", help="run in libcosim and compare with the fmpy master")
    cmp_.add_argument("system", choices=("osp", "ssp"))
    cmp_.add_argument("--hours", type=float, default=300.0)
    cmp_.add_argument("--controller", choices=("robust", "paper"), default="robust",
                      help="paper: load the paper-controller scenario too (osp only)")
    args = parser.parse_args(argv)
    dt_s = 60.0
    n = steps_of(args.hours * 3600.0, dt_s) if args.command == "compare" else 0
    if n is None:
        parser.error(f"--hours {args.hours!r} is not a whole number (>= 1) of "
                     f"{dt_s:g} s steps")
    if args.command == "scenarios":
        PAPER_CONTROLLER_SCENARIO.write_text(
            json.dumps(paper_controller_scenario(), indent=2) + "\n")
        print(PAPER_CONTROLLER_SCENARIO)
        for spec, path in SENSOR_SCENARIOS.items():
            path.write_text(json.dumps(sensor_fault_scenario(spec), indent=2) + "\n")
            print(path)
        return 0

    from orchestration.interop.fmus import ensure_built

    fmus = ensure_built()
    if args.command == "build":
        print(build_ssp(ssp_path()))
        return 0
    from orchestration.case.baseline import uncontrolled_baseline
    from orchestration.cosim.master import run_cosimulation
    from turbineshell.faults import parse_faults

    if args.system == "osp":
        case = {"faults": parse_faults(["stuck_on:7@50h"])}
        scenarios = [STUCK_ON_7_SCENARIO]
        if args.controller == "paper":
            from orchestration.case.study import controller_fmu_parameters
            from turbineshell.core.controller import controller_preset

            scenarios.append(PAPER_CONTROLLER_SCENARIO)
            case["controller_parameters"] = controller_fmu_parameters(
                controller_preset("paper"))
        result = run_osp(n, scenarios=scenarios)
    else:
        case = {"plant_parameters": SSD_PLANT_PARAMETERS,
                "controller_parameters": SSD_CONTROLLER_PARAMETERS}
        result = run_ssp(ensure_ssp(fmus), n, dt_s=dt_s)
    peak = uncontrolled_baseline(dt_s, n * dt_s).peak_m
    print(f"libcosim {args.system}: {n} steps in {result.wall_s:.1f} s "
          f"({1e6 * result.wall_s / n:.0f} us/step)")
    for scheme in ("jacobi", "gauss-seidel"):
        start = time.perf_counter()
        reference = run_cosimulation(fmus, duration_s=n * dt_s, dt_s=dt_s, record_every=1,
                                     scheme=scheme, **case)
        wall = time.perf_counter() - start
        print(f"vs fmpy master, {scheme} ({wall:.1f} s): "
              + json.dumps(compare(result, reference, peak), indent=None))
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "CHECK_OFF",
    "Connection",
    "ELEMENTS",
    "LibcosimError",
    "LibcosimResult",
    "N",
    "OSP_CONFIG",
    "PAPER_CONTROLLER_SCENARIO",
    "SCENARIO_DIR",
    "SENSOR_SCENARIOS",
    "SSD_CONTROLLER_PARAMETERS",
    "SSD_PLANT_PARAMETERS",
    "SSD_SOURCE",
    "SSP_NAME",
    "STUCK_ON_7_SCENARIO",
    "SYSTEMS_DIR",
    "build_ssp",
    "by_element",
    "check_scenario",
    "closed_loop_connections",
    "compare",
    "default_fmus",
    "ensure_ssp",
    "generated_systems",
    "main",
    "osp_config_for",
    "osp_connections",
    "osp_sources",
    "osp_text",
    "paper_controller_scenario",
    "plant_initial_outputs",
    "quiet_libcosim",
    "run_osp",
    "run_ssp",
    "sensor_fault_scenario",
    "ssd_sources",
    "ssd_text",
    "ssp_path",
]
