"""One closed-loop case end to end: configuration, baseline, co-simulation, files, summary.

Used by ``run.py``, the figure scripts and the Table 1 script, so they all
produce their numbers the same way.

Normalisation: every deflection in a summary is a percentage of the peak
|deflection| (all stations, all times) of the *nominal uncontrolled*
cooldown at the same step, over at least 300 h
(:func:`orchestration.case.baseline.uncontrolled_baseline`, the campaign's normaliser
too).
"""

from __future__ import annotations

import csv
import hashlib
import json
import re
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from orchestration.case.baseline import Baseline, uncontrolled_baseline
from orchestration.case.folders import (
    INCOMPLETE,
    FolderError,
    check_writable_folder,
    claimed_folder,
    clip_path,
    results_folder,
    shown_path,
)
from orchestration.cosim.master import SimulationError, run_cosimulation
from orchestration.interop.fmus import REPO_ROOT, ensure_built, fmu_dir
from turbineshell.core.controller import (
    DEFAULT_CONTROLLER,
    MODE_NAMES,
    ControllerParameters,
    controller_preset,
)
from turbineshell.core.results import Trajectory, loop_metrics, reported_metrics, summary_of
from turbineshell.core.sensors import SensorNoise
from turbineshell.core.units import (
    COOLDOWN_S,
    hours,
    kelvin_to_celsius,
    millimetres,
    percent_of,
)
from turbineshell.core.validation import steps_of
from turbineshell.faults import Fault
from turbineshell.files import (
    replaced_atomically,
)
from turbineshell.fmu.descriptions import name_of
from turbineshell.fmu.glue import MAX_STEP_S
from turbineshell.fmu.interface import CONTROLLER, ESTIMATOR, PLANT

__all__ = ["RunConfig", "SimulationError", "FolderError", "run_case", "summarise",
           "INCOMPLETE", "results_folder", "replaced_atomically", "check_writable_folder",
           "claimed_folder"]

GAIN_SCALE = 1e3  # K/mm -> K/m
#: Longest run [steps] (333 h at 1 s; about 1.2 GB): every step's results are held in memory.
MAX_STEPS = 1_200_000
#: Every N-th step goes to timeseries.csv unless ``--record-every`` says otherwise.
RECORD_EVERY_DEFAULT = 10
#: Longest default results folder name [characters]; a longer one keeps its beginning
#: and ends with a hash of the whole (a folder name may have 255 bytes).
MAX_SLUG_CHARS = 160


@dataclass
class RunConfig:
    """Everything that defines one case."""

    faults: list[Fault] = field(default_factory=list)
    mode: str = "full"
    duration_s: float = COOLDOWN_S
    dt_s: float = 60.0
    gain_K_per_m: tuple[float, ...] | None = None
    inner_offset_K: float | None = None
    hold_min_K: float | None = None
    out_dir: Path | None = None
    record_every: int = RECORD_EVERY_DEFAULT
    controller_name: str = DEFAULT_CONTROLLER
    isolation: bool = True
    duplex: bool = False
    noise_K: float = 0.0
    resolution_K: float = 0.0
    seed: int = 0
    supervisor_resets_s: tuple[float, ...] = ()

    @classmethod
    def from_cli(cls, args, faults) -> RunConfig:
        """The case given by ``run.py``'s arguments and parsed faults; ValueError if invalid."""
        gain = None
        if args.gain is not None and args.gain_matrix is not None:
            raise ValueError("give either --gain or --gain-matrix, not both")
        if args.gain is not None:
            gain = tuple((args.gain * GAIN_SCALE * np.eye(10)).ravel())
        if args.gain_matrix is not None:
            gain = tuple((read_gain_matrix(args.gain_matrix) * GAIN_SCALE).ravel())
        record_every = RECORD_EVERY_DEFAULT if args.record_every is None else args.record_every
        config = cls(faults=faults, mode=args.mode, duration_s=args.duration, dt_s=args.step,
                     gain_K_per_m=gain, inner_offset_K=args.inner_offset,
                     hold_min_K=args.hold, out_dir=args.out, record_every=record_every,
                     controller_name=args.controller, isolation=not args.no_isolation,
                     duplex=args.duplex_thermocouples,
                     noise_K=args.noise, resolution_K=args.resolution, seed=args.seed,
                     supervisor_resets_s=tuple(sorted(args.supervisor_reset)))
        try:
            config.noise()
        except ValueError as err:
            option = "--noise" if "sigma_K" in str(err) else "--resolution"
            raise ValueError(f"{option}: {err}") from None
        if config.dt_s > MAX_STEP_S:
            raise ValueError(f"--step {config.dt_s:g} s is longer than the FMUs' longest "
                             f"communication step, {MAX_STEP_S:g} s")
        steps = config.duration_s / config.dt_s
        if steps > MAX_STEPS:
            raise ValueError(f"--duration {config.duration_s:g} s at --step {config.dt_s:g} s is "
                             f"{steps:.3g} steps: at most {MAX_STEPS} (the results of every step "
                             f"are kept in memory, ~1 KB per step)")
        try:
            period = config.controller().sample_period_s  # validates every setting now
        except ValueError as err:
            option = next((opt for name, opt in _OPTION_OF.items() if str(err).startswith(name)),
                          "controller setting")
            raise ValueError(f"{option}: {err}") from None
        n_steps = steps_of(config.duration_s, config.dt_s)
        if n_steps is None:
            raise ValueError(f"--duration {config.duration_s:g} s is not a whole number of "
                             f"--step {config.dt_s:g} s")
        if steps_of(period, config.dt_s) is None:
            raise ValueError(f"--step {config.dt_s:g} s must divide the controller sample "
                             f"period {period:g} s")
        if args.record_every is not None and args.record_every > n_steps:
            shown = str(args.record_every)
            shown = shown if len(shown) <= 30 else f"{shown[:27]}... ({len(shown)} digits)"
            raise ValueError(f"--record-every {shown} is more than the {n_steps} steps of the "
                             f"run (--duration {config.duration_s:g} s at --step "
                             f"{config.dt_s:g} s): allowed 1..{n_steps}")
        for reset_s in config.supervisor_resets_s:
            if reset_s >= config.duration_s:
                raise ValueError(f"--supervisor-reset {reset_s / 3600:g} h is not before the "
                                 f"end of the run ({config.duration_s / 3600:g} h)")
        for fault in faults:
            if fault.kind.startswith("tc2_") and not config.duplex:
                raise ValueError(f"fault {fault.spec!r} fails the second element of a duplex "
                                 "thermocouple: it needs --duplex-thermocouples")
            if fault.onset_s >= config.duration_s:
                raise ValueError(f"fault {fault.spec!r} starts at {fault.onset_s / 3600:g} h, "
                                 f"not before the end of the run ({config.duration_s / 3600:g} h)")
        if args.gain is not None and args.gain < 0:
            raise ValueError(f"--gain {args.gain:g} K/mm is negative: the outer-loop gain must "
                             "be >= 0 (a negative gain bends the shell the wrong way)")
        if config.out_dir is not None:
            check_writable_folder(config.out_dir)
        return config

    def controller(self) -> ControllerParameters:
        """The core controller parameters of this case (validated)."""
        kwargs = {"mode": MODE_NAMES[self.mode]}
        if self.gain_K_per_m is not None:
            kwargs["gain_K_per_m"] = self.gain_K_per_m
        if self.inner_offset_K is not None:
            kwargs["inner_offset_K"] = self.inner_offset_K
        if self.hold_min_K is not None:
            kwargs["hold_min_K"] = self.hold_min_K
        # the check set for the transmitters the readings come through
        kwargs["transmitter_noise_K"] = self.noise_K
        kwargs["transmitter_resolution_K"] = self.resolution_K
        kwargs["duplex_thermocouples"] = self.duplex
        return controller_preset(self.controller_name, **kwargs)

    def noise(self) -> SensorNoise:
        """The thermocouples' transmitters of this case (validated)."""
        return SensorNoise(self.noise_K, self.resolution_K, seeds=(self.seed,))

    def controller_fmu_parameters(self) -> dict:
        """The same settings as controller-FMU parameter values."""
        return controller_fmu_parameters(self.controller())

    def plant_fmu_parameters(self) -> dict:
        """Plant-FMU parameters of this case (the hardware option)."""
        return {"isolation_contactors": self.isolation}

    def slug(self) -> str:
        """Folder name of the case's results: ``<controller>_<mode>_<faults>``, e.g.
        ``robust_full_stuck_on-7``, then each setting that changes the results and
        differs from its default, e.g. ``robust_full_nominal_duration-48h_gain-30``.

        Two cases with the same name give the same results, so two runs of different
        cases never share a default folder. A name longer than
        :data:`MAX_SLUG_CHARS` keeps its beginning and ends with a hash of the whole.
        """
        faults = "+".join(re.sub(r"\s+", "", f.spec).replace(":", "-").replace(",", "_")
                          .replace("@", "at") for f in self.faults) or "nominal"
        hardware = ("" if self.isolation else "-no-isolation") + ("-duplex" if self.duplex
                                                                  else "")
        name = "_".join([f"{self.controller_name}{hardware}_{self.mode}_{faults}",
                         *self._changed_settings()])
        if len(name) > MAX_SLUG_CHARS:
            digest = hashlib.sha256(name.encode()).hexdigest()[:16]
            name = f"{name[:MAX_SLUG_CHARS - 17]}_{digest}"
        return name

    def _changed_settings(self) -> list[str]:
        """``name-value`` of each setting that changes the results and differs from the
        default of this controller and mode, in a fixed order."""
        default = RunConfig(mode=self.mode, controller_name=self.controller_name)
        cp, cp0 = self.controller(), default.controller()
        out = []
        if self.duration_s != default.duration_s:
            out.append(f"duration-{_time_name(self.duration_s)}")
        if self.dt_s != default.dt_s:
            out.append(f"step-{_time_name(self.dt_s)}")
        gain, gain0 = cp.gain_matrix / GAIN_SCALE, cp0.gain_matrix / GAIN_SCALE
        if not np.array_equal(gain, gain0):
            diagonal = np.diag(gain)
            if np.array_equal(gain, np.diag(diagonal)) and np.all(diagonal == diagonal[0]):
                out.append(f"gain-{_number_name(diagonal[0])}")
            else:
                digest = hashlib.sha256(np.ascontiguousarray(gain, float).tobytes())
                out.append(f"gain-matrix-{digest.hexdigest()[:12]}")
        if cp.inner_offset_K != cp0.inner_offset_K:
            out.append(f"inner-offset-{_number_name(cp.inner_offset_K)}K")
        if cp.hold_min_K != cp0.hold_min_K:
            out.append(f"hold-{_number_name(kelvin_to_celsius(cp.hold_min_K))}C")
        if self.record_every != default.record_every:
            out.append(f"record-every-{self.record_every}")
        if self.noise().on:
            out.append(f"noise-{_number_name(self.noise_K)}K-resolution-"
                       f"{_number_name(self.resolution_K)}K-seed-{self.seed}")
        out += [f"reset-{_time_name(t)}" for t in self.supervisor_resets_s]
        return out

    def results_dir(self) -> Path:
        """The folder of the results: ``out_dir``, or ``results/<slug>`` in the checkout."""
        return Path(self.out_dir) if self.out_dir is not None else (
            REPO_ROOT / "results" / self.slug())

    def describe(self) -> dict:
        """The case as a JSON-ready dict (for summary.json)."""
        cp = self.controller()
        return {
            "controller": self.controller_name,
            "isolation_contactors": self.isolation,
            "duplex_thermocouples": self.duplex,
            "integral_diagonal_K_per_mm_h": list(np.diag(cp.integral_matrix) * 3600.0
                                                 / GAIN_SCALE),
            "accommodation": cp.accommodation,
            "blanket_limit_degC": kelvin_to_celsius(cp.blanket_limit_K),
            "faults": [f.spec for f in self.faults],
            "mode": self.mode,
            "duration_h": self.duration_s / 3600.0,
            "step_s": self.dt_s,
            "hold_min_degC": kelvin_to_celsius(cp.hold_min_K),
            "gain_diagonal_K_per_mm": list(np.diag(cp.gain_matrix) / GAIN_SCALE),
            "gain_is_diagonal": bool(np.count_nonzero(cp.gain_matrix - np.diag(
                np.diag(cp.gain_matrix))) == 0),
            "inner_offset_K": cp.inner_offset_K,
            "hysteresis_K": cp.hysteresis_K,
            "sample_period_s": cp.sample_period_s,
            "thermocouple_noise_K": self.noise_K,
            "thermocouple_resolution_K": self.resolution_K,
            "noise_seed": self.seed,
            "supervisor_resets_h": [t / 3600.0 for t in self.supervisor_resets_s],
        }


def controller_fmu_parameters(cp: ControllerParameters) -> dict:
    """Every setting of ``cp`` as controller-FMU parameter values (by variable name), so
    that a run, a system file or an importer can select ``paper`` or ``robust``."""
    from turbineshell.fmu.dataclass_params import scalar_fields

    n = cp.n_zones_per_half
    params = {"mode": cp.mode, "accommodation": cp.accommodation, "isolation": cp.isolation,
              "latency_compensation": cp.latency_compensation,
              "end_cell_inference": cp.end_cell_inference,
              "end_cell_thermocouples": cp.end_cell_thermocouples,
              "duplex_thermocouples": cp.duplex_thermocouples,
              "sensor_check": cp.sensor_check, "residual_persistence": cp.residual_persistence,
              "flatline_samples": cp.flatline_samples,
              "allocation_min_zones_out": cp.allocation_min_zones_out,
              "supervisor_zones": cp.supervisor_zones}
    params.update(dict(scalar_fields(cp)))
    for key, values in (("tc_threshold", cp.residual_threshold_K),
                        ("tc_jump", cp.jump_threshold_K),
                        ("natural_profile", cp.natural_profile_K),
                        ("y_desired", cp.desired_deflection_m)):
        params.update({name_of("controller", key, k + 1): v for k, v in enumerate(values)})
    for key, matrix in (("gain", cp.gain_matrix), ("integral_gain", cp.integral_matrix)):
        params.update({name_of("controller", key, (i + 1, j + 1)): float(matrix[i, j])
                       for i in range(n) for j in range(n)})
    return params


_OPTION_OF = {"hold_min_K": "--hold", "inner_offset_K": "--inner-offset",
              "gain_K_per_m": "--gain/--gain-matrix"}


def read_gain_matrix(path: Path) -> np.ndarray:
    """A 10 x 10 gain matrix [K/mm] from a comma-separated file."""
    try:
        matrix = np.loadtxt(path, delimiter=",", ndmin=2)
    except (OSError, ValueError) as err:
        raise ValueError(f"--gain-matrix {path}: {err}") from None
    if matrix.shape != (10, 10) or not np.isfinite(matrix).all():
        raise ValueError(f"--gain-matrix {path}: need 10 x 10 finite numbers [K/mm], "
                         f"got shape {matrix.shape}")
    return matrix


def summarise(result: Trajectory, config: RunConfig, peak_m: float,
              ppk_uncontrolled_m: float) -> dict:
    """Metrics of one run (deflections in % of the uncontrolled peak), in the units of
    ``summary.json``: the run's :class:`~turbineshell.core.results.LoopSummary`, by the
    rules the campaign's summaries use (:func:`~turbineshell.core.results.summary_of`),
    reported by :func:`~turbineshell.core.results.reported_metrics` (the names and
    conversions of the campaign's store and of the tables too), with the uncontrolled
    run's peak-to-peak and the final shell temperature and detected faults of the
    recording."""
    s = summary_of(result, config.controller())
    loop = loop_metrics(s)
    ppk_m = float(loop["peak_to_peak_m"][0])
    reported = reported_metrics(loop, 0, peak_m, float(result.time_s[-1]))
    return {
        "normaliser_uncontrolled_peak_mm": millimetres(peak_m),
        **reported,
        "uncontrolled_peak_to_peak_pct": percent_of(ppk_uncontrolled_m, peak_m),
        "reduction_vs_uncontrolled_pct": percent_of(1.0 - ppk_m / ppk_uncontrolled_m, 1.0),
        "final_mean_shell_temperature_degC": float(
            kelvin_to_celsius(result.shell_K[-1, :, 0].mean())),
        "detected_faults": detected_faults(result),
        "detected_thermocouple_faults": detected_thermocouple_faults(result),
    }


def _number_name(value: float) -> str:
    """A number as a folder name shows it: ``30``, ``0.5``, ``-2.5`` (12 digits)."""
    return f"{float(value):.12g}"


def _time_name(seconds: float) -> str:
    """A time as a folder name shows it: in h, else min, else s (``48h``, ``30s``)."""
    for unit, size in (("h", 3600.0), ("min", 60.0)):
        if seconds >= size and (seconds / size).is_integer():
            return f"{_number_name(seconds / size)}{unit}"
    return f"{_number_name(seconds)}s"


_FAULT_NAMES = {1: "failed", 2: "stuck closed", 3: "blanket thermocouple implausible"}


def detected_faults(result: Trajectory) -> list[dict]:
    """The heater faults the controller latched: zone, kind, detection time [h] and
    whether its isolation contactor was opened, in detection order."""
    if result.fault_kind is None:
        return []
    found = [{"zone": z + 1, "kind": _FAULT_NAMES[int(k)],
              "detected_h": float(hours(result.fault_time_s[..., 0][z])),
              "isolated": bool(result.isolate[..., 0][-1, z])}
             for z, k in enumerate(result.fault_kind[..., 0]) if k]
    return sorted(found, key=lambda f: (f["detected_h"], f["zone"]))


def detected_thermocouple_faults(result: Trajectory) -> list[dict]:
    """The zone thermocouples the controller flagged: zone, detection time [h] and, with
    duplex thermocouples, the element told faulty and out (1, 2; 0 none yet), in
    detection order."""
    if result.sensor_time_s is None:
        return []
    times = result.sensor_time_s[..., 0]
    out = (np.zeros(len(times), int) if result.element_out is None
           else result.element_out[..., 0])
    found = [{"zone": z + 1, "detected_h": float(hours(t)), "element_out": int(out[z])}
             for z, t in enumerate(times) if t >= 0]
    return sorted(found, key=lambda f: (f["detected_h"], f["zone"]))


def write_timeseries(path: Path, result: Trajectory, every: int) -> None:
    """CSV, time first, every ``every``-th communication point."""
    rows = np.arange(0, result.time_s.size, every)
    if rows[-1] != result.time_s.size - 1:  # always end with the final time
        rows = np.append(rows, result.time_s.size - 1)
    # references exist every `every` steps; the final row repeats the last one
    ref_rows = np.minimum(rows // every, result.references_K[..., 0].shape[0] - 1)
    columns = {"time_s": result.time_s[rows], "time_h": result.time_s[rows] / 3600.0}
    P, E, C = PLANT, ESTIMATOR, CONTROLLER
    # columns named after the FMU variables (and their unit, see PortGroup.column)
    for z in range(20):
        columns[P["T_zone"].column(z + 1)] = result.zone_K[..., 0][rows, z]
    for z in range(20):
        columns[C["T_ref"].column(z + 1)] = result.references_K[..., 0][ref_rows, z]
    for z in range(20):
        columns[C["heater_cmd"].column(z + 1)] = result.heater_command[..., 0][rows, z].astype(int)
    for z in range(20):
        columns[f"heater_input_{z + 1}"] = result.heater_on[..., 0][rows, z].astype(int)
    for z in range(20):
        columns[C["isolate"].column(z + 1)] = result.isolate[..., 0][rows, z].astype(int)
    for z in range(20):
        columns[P["P_heater"].column(z + 1)] = result.power_W[..., 0][rows, z]
    for j in range(10):
        columns[E["y_station"].column(j + 1)] = result.deflection_m[..., 0][rows, j]
    columns[E["y_mid"].column()] = result.deflection_m[..., 0][rows, -1]
    for j in range(10):
        columns[C["y_est"].column(j + 1)] = result.deflection_estimate_m[..., 0][rows, j]
    columns[P["T_rotor"].column()] = result.rotor_K[..., 0][rows]
    columns[P["blanket_max"].column()] = result.blanket_K[..., 0][rows].max(axis=1)
    columns[P["E_heater"].column()] = result.heater_energy_J[..., 0][rows]
    columns[P["E_loss"].column()] = result.loss_energy_J[..., 0][rows]
    with replaced_atomically(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        writer.writerows(zip(*(np.asarray(c).tolist() for c in columns.values()),
                             strict=True))


def format_summary(metrics: dict, config: RunConfig, out_dir: Path) -> str:
    """The text summary ``run.py`` prints."""
    faults = ", ".join(f.spec for f in config.faults) or "none"
    hold = metrics["time_to_hold_h"]
    hardware = ("no isolation contactors" if not config.isolation else
                "isolation contactors" if config.controller().isolation else
                "isolation contactors, never opened")
    detected = "; ".join(
        f"zone {f['zone']} {f['kind']} at {f['detected_h']:.2f} h"
        + (", isolated" if f["isolated"] else "") for f in metrics["detected_faults"]) or "none"
    lines = [
        f"case: controller {config.controller_name} ({hardware}), mode {config.mode}, "
        f"faults {faults}, {config.duration_s / 3600:g} h at {config.dt_s:g} s",
        f"  mid-span peak-to-peak : {metrics['peak_to_peak_pct']:6.1f} % of the uncontrolled "
        f"peak ({metrics['peak_to_peak_mm']:.3f} mm); uncontrolled "
        f"{metrics['uncontrolled_peak_to_peak_pct']:.1f} %",
        f"  reduction             : {metrics['reduction_vs_uncontrolled_pct']:6.1f} % against "
        "the uncontrolled cooldown",
        f"  mid-span max / min    : {metrics['mid_span_max_pct']:6.1f} % / "
        f"{metrics['mid_span_min_pct']:.1f} %",
        "  time to hold          : " + (f"{hold:6.1f} h" if hold is not None else "not reached"),
        f"  relay operations      : {metrics['relay_operations_total']} in total, at most "
        f"{metrics['relay_operations_max_zone']} for one zone "
        f"({metrics['relay_operations_per_zone_per_day_max']:.0f} per day)",
        f"  heater energy         : {metrics['heater_energy_kWh']:.0f} kWh "
        f"(mean {metrics['mean_heater_power_kW']:.1f} kW); hottest blanket "
        f"{metrics['max_blanket_temperature_degC']:.0f} degC",
        f"  faults detected       : {detected}",
        "  thermocouples flagged : " + ("; ".join(
            f"zone {f['zone']} at {f['detected_h']:.2f} h"
            + (f" (duplex element {f['element_out']} out)" if f["element_out"] else "")
            for f in metrics["detected_thermocouple_faults"]) or "none"),
        "  supervisor            : " + _supervisor_line(metrics),
        f"  results               : {shown_path(out_dir)}",
    ]
    return "\n".join(lines)


def _supervisor_line(metrics: dict) -> str:
    """What the supervisor did, as ``run.py`` prints it."""
    relearnt, safe = metrics.get("shares_relearnt_h"), metrics.get("safe_mode_h")
    said = []
    if relearnt is not None:
        said.append(f"blankets' shares learnt anew at {relearnt:.2f} h (flags of several "
                    "zones at once released: a plant change, no sensor's fault)")
    if safe is not None:
        said.append(f"safe mode latched at {safe:.2f} h (every heater off; left only by "
                    "a reset, --supervisor-reset)")
    return "; ".join(said) or "no action"


def run_case(config: RunConfig, *, progress: bool = True, plots: bool = True,
             rebuild: bool = False, log=None, command: str | None = None) -> str:
    """Claim the results folder, build if needed, run baseline and case, write
    CSV/JSON/PNG; return the summary text.

    The folder (:meth:`RunConfig.results_dir`) is claimed first
    (:func:`claimed_folder`), so a folder that cannot be written or that another run
    is writing is refused (:class:`FolderError`) before any long work, and no other run
    writes there until this one has finished.
    """
    out_dir = config.results_dir()
    label = f"--out {clip_path(out_dir)}" if config.out_dir is not None else (
        f"the results folder {shown_path(out_dir)}")
    with claimed_folder(out_dir, label, " ".join(sys.argv) if command is None else command):
        fmus = ensure_built(force=rebuild, log=log)
        base = uncontrolled_baseline(config.dt_s, config.duration_s, log=log)
        result = cosimulate(fmus, config, progress=progress)
        metrics = summarise(result, config, base.peak_m, base.ppk_m)
        summary = {"config": config.describe(), "metrics": metrics,
                   "fmus": {k: str(v) for k, v in fmus.items()}, "fmu_dir": str(fmu_dir()),
                   "baseline_cache": None if base.path is None else str(base.path)}
        with results_folder(out_dir):
            write_timeseries(out_dir / "timeseries.csv", result, config.record_every)
            if plots:
                draw_case(result, config, base, out_dir)
            with replaced_atomically(out_dir / "summary.json") as tmp:
                tmp.write_text(json.dumps(summary, indent=2, default=_json) + "\n")
    return format_summary(metrics, config, out_dir)


def cosimulate(fmus, config: RunConfig, progress: bool = False) -> Trajectory:
    """The co-simulation of one case, with an optional progress bar."""
    n_steps = steps_of(config.duration_s, config.dt_s)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", desc=config.slug(), leave=False)
    try:
        return run_cosimulation(
            fmus, duration_s=config.duration_s, dt_s=config.dt_s,
            controller_parameters=config.controller_fmu_parameters(),
            plant_parameters=config.plant_fmu_parameters(), faults=config.faults,
            progress=bar.update if bar else None, record_every=config.record_every,
            noise=config.noise(), supervisor_resets_s=config.supervisor_resets_s)
    finally:
        if bar is not None:
            bar.close()


def draw_case(result: Trajectory, config: RunConfig, base: Baseline, out_dir: Path) -> None:
    """The paper's Figure 5 style profiles and the mid-span history against the baseline."""
    from orchestration.case.plots import plot_mid_span_comparison, plot_profiles
    from turbineshell.core import DeflectionModel, ShellParameters

    params = ShellParameters()
    peak = base.peak_m
    faults = ", ".join(f.spec for f in config.faults) or "no faults"
    marks = [h for h in (0, 37, 117) if h * 3600.0 <= result.time_s[-1]]
    plot_profiles(result, params.node_positions_m / params.span_m,
                  DeflectionModel(params).stations_m / params.span_m, peak, marks,
                  out_dir / "profiles.png",
                  f"Controlled cooldown, mode {config.mode}, {faults}")
    plot_mid_span_comparison(
        {f"mode {config.mode}, {faults}": (result.time_s, result.deflection_m[..., 0][:, -1]),
         "uncontrolled, no faults": (base.time_s, base.mid_m)},
        peak, out_dir / "midspan.png", "Mid-span deflection")


def _json(obj):
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if hasattr(obj, "__dataclass_fields__"):
        return asdict(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
