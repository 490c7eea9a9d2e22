"""Closed-loop cooldown of the steam-turbine shell through the three FMUs, with faults.

    python orchestration/run.py --fault stuck_on:7
    python orchestration/run.py --fault stuck_on:7 --controller paper
    python orchestration/run.py --fault failed:15,16 --mode inner --duration 200h

The command parses and delegates: :mod:`turbineshell.faults` parses the
faults, :mod:`orchestration.interop.fmus` builds the FMUs if missing or stale,
:mod:`orchestration.cosim.master` runs the co-simulation and
:mod:`orchestration.case.study` turns it into files and a summary.

Exit status: 0 done; 2 bad arguments or fault specification, or an output folder
that cannot be written or that another run is writing; 3 the FMUs could not be built
or validated; 4 the co-simulation failed (an FMU reported an error); 130 interrupted
by Ctrl-C (SIGINT), 143 by SIGTERM. Every argument and the output folder are checked
before any simulation work. An interrupted run writes nothing, or, if it was writing
its results, leaves its folder marked incomplete (an ``INCOMPLETE`` file, no
``summary.json``).

One run writes a results folder at a time: it holds the folder's lock (``.lock``, with
its pid and command) from the start to the end, and a second run on the same folder
is refused at once. The default folder, ``results/<controller>_<mode>_<faults>``, also
names every setting that differs from its default (``_duration-48h_gain-30``), so
runs of different cases never share one
(:meth:`orchestration.case.study.RunConfig.slug`).
"""

from __future__ import annotations

import argparse
import re
import shlex
import sys
from pathlib import Path

import numpy as np

from turbineshell.core.controller import ROBUST_DESIGN
from turbineshell.core.units import COOLDOWN_S, celsius_to_kelvin

EXIT_OK, EXIT_USAGE, EXIT_BUILD, EXIT_SIMULATION = 0, 2, 3, 4
_TEMPERATURE = re.compile(r"^\s*([-+]?[0-9]*\.?[0-9]+)\s*(C|K|degC)\s*$", re.ASCII)
#: A number in ASCII digits (``float`` also takes other scripts' digits and ``_``), or
#: inf or nan, which are then refused by name.
_NUMBER = re.compile(r"\s*[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
                     r"|(?i:inf|infinity|nan))\s*", re.ASCII)
#: Most digits of --record-every that are read (any count of steps has fewer).
_MAX_INT_DIGITS = 30


def _shown(text: str) -> str:
    from turbineshell.faults import excerpt

    return excerpt(text)


def positive_time(text: str) -> float:
    """argparse type: a positive time with unit s, min, h or d, in seconds."""
    from turbineshell.faults import FaultSpecError, parse_time

    try:
        value = parse_time(text)
    except FaultSpecError as err:
        why = ("is too large" if "not finite" in str(err).splitlines()[0] else
               "is not a time with unit s, min, h or d (e.g. 300h, 60s)")
        raise argparse.ArgumentTypeError(f"{_shown(text)} {why}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{_shown(text)} must be positive")
    return value


def _temperature(text: str) -> float:
    m = _TEMPERATURE.match(text)
    if not m:
        raise argparse.ArgumentTypeError(
            f"{_shown(text)} is not a temperature with unit C or K (e.g. 300C, 573.15K)")
    value = float(m.group(1))
    return celsius_to_kelvin(value) if m.group(2) in ("C", "degC") else value


def _finite(text: str) -> float:
    if not _NUMBER.fullmatch(text):
        raise argparse.ArgumentTypeError(f"{_shown(text)} is not a number (ASCII digits)")
    value = float(text)
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"{_shown(text)} is not a finite number")
    return value


def _out_folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError(
            f"{text!r} is empty: give a folder (e.g. results/case1; '.' for this one)"
            if not text else f"{_shown(text)} is blank: give a folder (e.g. results/case1)")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{_shown(text)} contains a NUL character")
    return Path(text)


#: Options whose value may start with '-' (argparse would read "-5h" as an option).
_SIGNED_VALUE_OPTIONS = ("--duration", "--step", "--gain", "--inner-offset", "--hold", "--noise",
                         "--resolution", "--supervisor-reset")


def _join_signed_values(argv: list[str]) -> list[str]:
    """``["--duration", "-5h"]`` -> ``["--duration=-5h"]`` so the value is parsed and named."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in _SIGNED_VALUE_OPTIONS and i + 1 < len(argv) and re.match(
                r"^-[0-9.]", argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _positive_int(text: str) -> int:
    digits = text.strip()
    significant = digits.lstrip("0")
    if not re.fullmatch(r"[0-9]+", digits, re.ASCII) or not significant:
        raise argparse.ArgumentTypeError(
            f"{_shown(text)} is not a whole number >= 1 (ASCII digits)")
    if len(significant) > _MAX_INT_DIGITS:  # int() refuses over 4300 digits
        raise argparse.ArgumentTypeError(
            f"{_shown(text)} is too large: at most the number of steps of the run")
    return int(significant)


def _seed(text: str) -> int:
    digits = text.strip()
    if not re.fullmatch(r"[0-9]{1,19}", digits, re.ASCII) or int(digits) >= 2 ** 63:
        raise argparse.ArgumentTypeError(
            f"{_shown(text)} is not a seed: a whole number 0..2**63-1 (ASCII digits)")
    return int(digits)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``run.py``, with the fault grammar in its help."""
    from turbineshell.faults import grammar_help

    parser = argparse.ArgumentParser(
        prog="run.py",
        description="Closed-loop cooldown of a steam-turbine shell after a hot shutdown, "
                    "co-simulated through the plant, deflection-estimator and controller FMUs, "
                    "with faults injected as FMU parameter and input overrides.",
        epilog=grammar_help() + "\n\nexit status: 0 done, 2 bad arguments or output folder "
               "(unwritable, or in use by another run), 3 FMU build failed, 4 co-simulation "
               "failed, 130 interrupted",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="fault to inject (repeatable), e.g. stuck_on:7 or failed:15@50h")
    parser.add_argument("--controller", choices=("robust", "paper"), default="robust",
                        help="robust: the designed cascade with integral action, fault "
                             "accommodation and contactor isolation (default); paper: the "
                             "paper's controller (K = 50 K/mm, 2 K relay band)")
    parser.add_argument("--no-isolation", action="store_true",
                        help="plant without the per-zone isolation contactors (the paper's "
                             "hardware; with --controller paper they are never opened anyway)")
    parser.add_argument("--duration", type=positive_time, default=COOLDOWN_S, metavar="TIME",
                        help="simulated time after shutdown (default 300h)")
    parser.add_argument("--step", type=positive_time, default=60.0, metavar="TIME",
                        help="communication step (default 60s)")
    parser.add_argument("--mode", choices=("full", "inner", "off"), default="full",
                        help="controller: full cascade (default), inner relay loop only, "
                             "or off (heaters never on)")
    parser.add_argument("--gain", type=_finite, default=None, metavar="K_PER_MM",
                        help="diagonal proportional outer-loop gain [K/mm] (default: the "
                             f"controller's, robust {ROBUST_DESIGN.proportional_K_per_mm:g}, "
                             "paper 50)")
    parser.add_argument("--gain-matrix", type=Path, default=None, metavar="CSV",
                        help="full 10x10 outer-loop gain matrix [K/mm], comma separated")
    parser.add_argument("--inner-offset", type=_finite, default=None, metavar="K",
                        help="fixed upper-minus-lower reference offset of --mode inner [K]")
    parser.add_argument("--hold", type=_temperature, default=None, metavar="TEMP",
                        help="minimum hold temperature, e.g. 300C (default 300C)")
    parser.add_argument("--duplex-thermocouples", action="store_true",
                        help="a duplex thermocouple (two elements) in each zone: the hardware "
                             "option; faults tc2_* fail the second elements")
    parser.add_argument("--noise", type=_finite, default=0.0, metavar="K",
                        help="thermocouple noise, standard deviation in K on every zone and "
                             "blanket reading (default 0: exact readings)")
    parser.add_argument("--resolution", type=_finite, default=0.0, metavar="K",
                        help="transmitter quantisation step in K (default 0: none)")
    parser.add_argument("--seed", type=_seed, default=0, metavar="N",
                        help="seed of the noise stream, 0..2**63-1 (default 0)")
    parser.add_argument("--supervisor-reset", type=positive_time, action="append",
                        default=[], metavar="TIME",
                        help="an operator's explicit reset of the robust controller's safe "
                             "mode at TIME, e.g. 60h (repeatable; the safe mode, latched by "
                             "the supervisor, is left only so)")
    parser.add_argument("--out", type=_out_folder, default=None, metavar="DIR",
                        help="output folder (default results/<controller>_<mode>_<faults>, "
                             "then each changed setting, e.g. _duration-48h_gain-30); one "
                             "run at a time writes a folder")
    parser.add_argument("--record-every", type=_positive_int, default=None, metavar="N",
                        help="write every N-th step to the CSV, N at most the number of "
                             "steps (default 10)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--rebuild", action="store_true", help="rebuild the FMUs first")
    return parser


def main(argv=None) -> int:
    """Parse, delegate, report; returns the exit status."""
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(_join_signed_values(argv))
    from orchestration.case import study
    from orchestration.process import Interrupted, stop_on_signals
    from turbineshell.faults import FaultSpecError, parse_faults
    from turbineshell.fmu.build import BuildError

    def usage_error(err) -> int:
        parser.print_usage(sys.stderr)
        print(f"run.py: error: {err}", file=sys.stderr)
        return EXIT_USAGE

    try:
        faults = parse_faults(args.fault)
        config = study.RunConfig.from_cli(args, faults)
    except (FaultSpecError, ValueError) as err:
        return usage_error(err)
    try:
        with stop_on_signals():
            report = study.run_case(config, progress=not args.no_progress,
                                    plots=not args.no_plots, rebuild=args.rebuild, log=print,
                                    command=shlex.join(["run.py", *argv]))
    except study.FolderError as err:
        return usage_error(err)
    except Interrupted as stop:
        where = (f"{stop.incomplete} is marked incomplete" if getattr(stop, "incomplete", None)
                 else "nothing was written")
        print(f"run.py: interrupted by {stop.name}; {where}", file=sys.stderr)
        return stop.status
    except BuildError as err:
        print(f"run.py: FMU build failed: {err}", file=sys.stderr)
        return EXIT_BUILD
    except study.SimulationError as err:
        print(f"run.py: co-simulation failed: {err}", file=sys.stderr)
        return EXIT_SIMULATION
    print(report)
    return EXIT_OK


def console_main() -> None:
    """Entry point of ``turbineshell-run``: :func:`main`, then
    :func:`orchestration.cosim.fmi.exit_now` (no interpreter teardown after FMUs were loaded)."""
    from orchestration.process import exit_now

    exit_now(main())


if __name__ == "__main__":
    console_main()
