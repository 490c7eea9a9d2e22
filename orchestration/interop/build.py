"""Build everything a user imports: the three FMUs (when missing or stale) and the
``.ssp`` package of the closed loop made from them.

Command line (what ``./build_fmus.sh`` runs)::

    python -m orchestration.interop.build [--force] [--quiet] [NAME ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orchestration.interop.fmus import FMU_SOURCES, ensure_built, fmu_dir
from orchestration.interop.ssp import ensure_ssp
from turbineshell.fmu.build import BuildError

__all__ = ["build_all", "main"]


def build_all(names=None, force: bool = False, log=None) -> dict[str, Path]:
    """:func:`~orchestration.interop.fmus.ensure_built`, then the ``.ssp`` when all three
    FMUs are there (it packages all three, so it is rebuilt when one is)."""
    out = ensure_built(names, force=force, log=log)
    if set(out) == set(FMU_SOURCES):
        ensure_ssp(out, log=log)
    return out


def main(argv=None) -> int:
    """Build the FMUs; exit status 0 on success, 1 on a build or validation failure."""
    parser = argparse.ArgumentParser(
        prog="python -m orchestration.interop.build",
        description=f"Build and validate the project's FMUs into {fmu_dir()}.",
    )
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build (default all: {', '.join(FMU_SOURCES)})")
    parser.add_argument("--force", action="store_true", help="rebuild even if current")
    parser.add_argument("--quiet", action="store_true", help="print only errors")
    args = parser.parse_args(argv)
    log = None if args.quiet else (lambda msg: print(msg, flush=True))
    try:
        paths = build_all(args.names or None, force=args.force, log=log)
    except BuildError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    if log:
        for name, path in paths.items():
            log(f"{name}: {path} (validated: fmpy validate_fmu, fmutool -check)")
    return 0


if __name__ == "__main__":
    from orchestration.process import exit_now

    exit_now(main())  # (no interpreter teardown after FMUs were loaded: see exit_now)
