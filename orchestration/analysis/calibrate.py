"""Calibrate the plant to the paper's uncontrolled cooldown and size the heaters.

    python -m orchestration.analysis.calibrate                       # refit the d11 preset
    python -m orchestration.analysis.calibrate --free blanket_loss_upper_W_per_K:1:6 \\
        --free rotor_heat_capacity_J_per_K:11e6:25e6 --cooldown 8d

The command parses and delegates to :mod:`orchestration.analysis.calibration`: it
fits the free parameters (default: the lower half's mass per metre and the
insulation loss of an upper zone), each within its plausible bounds, to the
uncontrolled-cooldown targets (mid-span peak-to-peak 133 % of the peak, 7 days
to a 150 degC mean shell temperature) with ``scipy.optimize.least_squares``,
prints every target with its value, its accepted range and its residual, then
sizes the heater power by bisection so that the paper's controller holds
lower-shell losses x6 and not x7, and writes the preset as JSON. Table 1 is
never a target.

Exit status: 0 every target met; 1 a target missed (the preset is still
written, marked so); 2 bad arguments; 130 interrupted by Ctrl-C (SIGINT), 143 by
SIGTERM (no preset written).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import asdict, replace
from pathlib import Path

from turbineshell.core.units import kelvin_to_celsius
from turbineshell.files import (
    make_folders,
    probe_folder,
    remove_created_folders,
    replaced_atomically,
    temporary_path,
)

EXIT_OK, EXIT_MISSED, EXIT_USAGE = 0, 1, 2


#: A bound of ``--free``: a number in ASCII digits (inf and nan are read to be refused).
_NUMBER = re.compile(r"\s*[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
                     r"|(?i:inf|infinity|nan))\s*", re.ASCII)
#: A preset name: a plain file-name stem (it names ``<out>/<name>.json``).
_STEM = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,99}", re.ASCII)
_FREE_FORM = ("NAME:LOWER:UPPER with finite numbers LOWER < UPPER in the field's SI unit "
              "(e.g. blanket_loss_upper_W_per_K:1:6)")


def _free(text: str):
    from orchestration.analysis.calibration import FreeParameter
    from turbineshell.faults import excerpt

    parts = text.split(":")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{excerpt(text)} is not {_FREE_FORM}")
    bounds = []
    for which, part in zip(("lower", "upper"), parts[1:], strict=True):
        value = float(part) if _NUMBER.fullmatch(part) else None
        if value is None or not math.isfinite(value):
            raise argparse.ArgumentTypeError(
                f"{excerpt(text)}: the {which} bound {excerpt(part)} is not a finite number: "
                f"give {_FREE_FORM}")
        bounds.append(value)
    try:
        return FreeParameter(parts[0], *bounds)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _stem(text: str) -> str:
    from turbineshell.faults import excerpt

    if not _STEM.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f"{excerpt(text)} is not a plain file-name stem: 1 to 100 ASCII letters, digits, "
            "'_', '-', '+' or '.', not starting with '.' or '-', no '/' (e.g. d11; it names "
            "<out>/<name>.json)")
    return text


def _folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError(
            f"{text!r} is empty: give a folder (e.g. results/calibration)")
    return Path(text)


def _cooldown_time(text: str) -> float:
    from orchestration.run import positive_time

    value = positive_time(text)
    if not 3600.0 <= value <= 1e8:
        raise argparse.ArgumentTypeError(f"{text!r} must be between 1 h and 1e8 s")
    return value


def _fraction(text: str) -> float:
    try:
        value = float(text.rstrip("%")) / (100.0 if text.endswith("%") else 1.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (e.g. 1.33 or 133%)") from None
    if not (math.isfinite(value) and 1.0 <= value <= 2.0):
        raise argparse.ArgumentTypeError(f"{text!r} must lie between 1.0 and 2.0 (100-200 %)")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``turbineshell-calibrate``."""
    from turbineshell.core import PRESETS

    parser = argparse.ArgumentParser(
        prog="turbineshell-calibrate",
        description="Fit the plant to the paper's uncontrolled cooldown (Figure 2) within "
                    "plausible bounds, size the heaters for the x6-held/x7-not cliff, and "
                    "write the preset as JSON.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Free parameters are fields of ShellParameters or HotShutdownProfile in SI "
               "units, NAME:LOWER:UPPER; the default pair is\n"
               "  mass_per_length_lower_kg_per_m:5867:11000 blanket_loss_upper_W_per_K:1:6\n"
               "Exit status: 0 all targets met, 1 a target missed, 2 bad arguments.")
    parser.add_argument("--start", default="d11", choices=sorted(PRESETS),
                        help="preset to start from; its other values stay (default d11)")
    parser.add_argument("--free", action="append", type=_free, metavar="NAME:LOWER:UPPER",
                        help="a free parameter with its plausible bounds (repeat; as many as "
                             "fitted targets, two, makes the fit exact)")
    parser.add_argument("--peak-to-peak", type=_fraction, default=1.33,
                        help="mid-span peak-to-peak / peak (default 1.33, the paper's 133 %%)")
    parser.add_argument("--cooldown", type=_cooldown_time, default=7 * 86400.0,
                        help="time to a 150 degC mean shell temperature (default 7d)")
    parser.add_argument("--no-heater", action="store_true",
                        help="skip the heater sizing (closed-loop runs, ~15 s)")
    parser.add_argument("--name", type=_stem, default="d11",
                        help="preset name in the JSON and its file name, a plain file-name "
                             "stem (default d11)")
    parser.add_argument("--out", type=_folder, default=Path("results/calibration"),
                        help="folder for <name>.json (default results/calibration)")
    return parser


def preset_record(name, result, sizing, params, profile) -> dict:
    """JSON-ready record of a calibrated preset: every field, the fit and the sizing."""
    def clean(obj):
        if isinstance(obj, dict):
            return {k: clean(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return [clean(v) for v in obj]
        if isinstance(obj, float) and not math.isfinite(obj):
            return None
        return obj

    return clean({
        "name": name,
        "ShellParameters": asdict(params),
        "HotShutdownProfile": asdict(profile),
        "calibration": {
            "free": [asdict(f) for f in result.free],
            "start": list(result.start),
            "values": list(result.values),
            "metrics": asdict(result.metrics),
            "residuals": {"peak_to_peak_pct_points": float(result.residuals[0]),
                          "cooldown_h": float(result.residuals[1])},
            "met": result.met,
            "evaluations": result.evaluations,
            "success": result.success,
        },
        "heater_sizing": None if sizing is None else asdict(sizing),
    })


def load_preset(path: Path):
    """``(ShellParameters, HotShutdownProfile)`` from a JSON preset written by this command."""
    from turbineshell.core import HotShutdownProfile, ShellParameters

    record = json.loads(Path(path).read_text())
    shell = dict(record["ShellParameters"])
    shell["lower_loss_profile"] = tuple(shell["lower_loss_profile"])
    return ShellParameters(**shell), HotShutdownProfile(**record["HotShutdownProfile"])


def print_fit(result, targets, log=print) -> None:
    """Log the calibrated parameters and each target, met or missed."""
    m = result.metrics
    log("free parameters (start -> calibrated, bounds):")
    for f, a, b in zip(result.free, result.start, result.values, strict=True):
        log(f"  {f.name:34s} {a:12.6g} -> {b:12.6g}   [{f.lower:g}, {f.upper:g}]")
    lo, hi = targets.smaller_lobe_range
    c_lo, c_hi = (t / 86400.0 for t in targets.cooldown_range_s)
    rows = [
        ("first step", f"{100 * m.first_step:.2f} % of peak",
         f"<= {100 * targets.first_step_max:.0f} %", ""),
        ("one sign change, U then reverse-U",
         f"{m.sign_changes} (sag {m.sag_time_s / 3600:.1f} h, "
         f"zero {m.crossing_time_s / 3600:.1f} h, hog {m.hog_time_s / 3600:.1f} h)",
         "1, sag first", ""),
        ("smaller lobe", f"{100 * m.smaller_lobe:.1f} %", f"{100 * lo:.0f}-{100 * hi:.0f} %", ""),
        ("peak-to-peak", f"{100 * m.peak_to_peak:.2f} %",
         f"{100 * targets.peak_to_peak:.0f} +- {100 * targets.peak_to_peak_tolerance:.0f} %",
         f"{result.residuals[0]:+.2e} % points"),
        ("cooldown time", f"{m.cooldown_time_s / 86400:.3f} d to 150 degC",
         f"{c_lo:.0f}-{c_hi:.0f} d", f"{result.residuals[1]:+.2e} h"),
    ]
    log("targets (uncontrolled, heaters off, 300 h at 60 s, mid-span / own peak):")
    for name, value, accepted, residual in rows:
        mark = "met" if result.met[name] else "MISSED"
        log(f"  {name:34s} {value:44s} accepted {accepted:14s} {mark:6s} {residual}")
    start, end = kelvin_to_celsius(m.mean_shell_start_K), kelvin_to_celsius(m.mean_shell_end_K)
    log(f"  peak deflection {1e3 * m.peak_m:.3f} mm; mean shell {start:.1f} -> {end:.1f} degC; "
        f"{result.evaluations} cooldowns simulated")


def print_sizing(sizing, held, not_held, log=print) -> None:
    """Log the heater sizing and the duty of the lower zones at both loss factors."""
    log(f"heater power: x{sizing.held_factor:g} lower-shell losses held from "
        f"{sizing.min_power_held_W / 1e3:.2f} kW, x{sizing.not_held_factor:g} from "
        f"{sizing.min_power_not_held_W / 1e3:.2f} kW: {sizing.power_W / 1e3:.2f} kW per zone")
    for c in (held, not_held):
        duty = " ".join(f"{d:4.2f}" for d in c.duty_lower)
        log(f"  x{c.loss_lower_factor:g}: {'held' if c.held else 'NOT held'}; lower-zone duty over "
            f"the last 100 h (zones 11-20): {duty}; worst mean shortfall "
            f"{max(c.shortfall_K):.1f} K")


def run(args, log=print) -> int:
    """Calibrate, size the heaters and write the preset record; returns the exit status."""
    from orchestration.analysis.calibration import (
        DEFAULT_FREE,
        CooldownTargets,
        calibrate,
        hold_capacity,
        size_heater,
    )
    from turbineshell.core import preset

    params, profile = preset(args.start)
    targets = CooldownTargets(peak_to_peak=args.peak_to_peak, cooldown_time_s=args.cooldown)
    result = calibrate(params, profile, targets, args.free or DEFAULT_FREE)
    print_fit(result, targets, log)
    sizing = None
    params, profile = result.params, result.profile
    if not args.no_heater:
        sizing = size_heater(params, profile, lower_W=1e3, upper_W=2e5, resolution_W=250.0)
        params = replace(params, heater_power_W=sizing.power_W)
        checks = [hold_capacity(params, profile, f) for f in (sizing.held_factor,
                                                              sizing.not_held_factor)]
        print_sizing(sizing, *checks, log=log)
    path = args.out / f"{args.name}.json"
    with replaced_atomically(path) as tmp:  # an interrupt leaves no half-written preset
        tmp.write_text(json.dumps(preset_record(args.name, result, sizing, params, profile),
                                  indent=2) + "\n")
    log(f"preset written: {path}")
    return EXIT_OK if result.success else EXIT_MISSED


def main(argv=None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:  # before the fit: the folder exists and takes <name>.json's temporary file
        created = make_folders(args.out)
        try:
            probe_folder(args.out, temporary_path(args.out / f"{args.name}.json").name)
        except OSError:
            remove_created_folders(created)
            raise
    except OSError as exc:
        print(f"turbineshell-calibrate: --out {args.out}: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_USAGE
    from orchestration.process import Interrupted, stop_on_signals

    try:
        with stop_on_signals():
            return run(args)
    except ValueError as exc:
        print(f"turbineshell-calibrate: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Interrupted as stop:
        print(f"turbineshell-calibrate: interrupted by {stop.name}; no preset written",
              file=sys.stderr)
        return stop.status


if __name__ == "__main__":
    sys.exit(main())
