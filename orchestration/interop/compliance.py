"""FMI compliance checks of the built FMUs: one table, one exit status.

For every FMU in the FMU folder (default ``build/fmus/`` or ``$TURBINESHELL_FMU_DIR``)::

    fmpy validate       fmpy.validation.validate_fmu problems        (static)
    fmutool -check      fmu-manipulation-toolbox semantic check      (static)
    default experiment  <DefaultExperiment> present, startTime < stopTime, stepSize > 0
                        dividing the duration
    libcosim            loads as a libcosim local slave, its variable set (name,
                        valueReference, type, causality, variability) equals the
                        modelDescription's, 3 steps of 60 s reach t = 180e9 ns with
                        every Real output finite
    simulate_fmu        ``fmpy.simulate_fmu(path)`` with the FMU's default experiment
                        reaches stopTime with every recorded value finite
    FMI semantics       under fmpy, with the inputs at their start values: doStep before
                        and during initialisation, with a step of 0 or NaN, from a wrong
                        communication point and after terminate answers fmi2Error;
                        3 steps replayed after fmi2SetFMUstate, and after a serialise /
                        deserialise round trip, equal the first 3 bit for bit; a second
                        fmi2FreeInstance is harmless

The two static checks are :func:`turbineshell.fmu.build.validate`.  The checks that
load the binary run in a fresh interpreter each (``--worker CHECK FMU``): pythonfmu
FMUs in one process share one interpreter and the bundled ``turbineshell`` package,
so one FMU's check could depend on another's.  Observed: after ``simulate_fmu`` of
the plant (which deletes its unzip folder), the controller cannot be instantiated in
the same process (``No module named 'turbineshell.core.controller'``).

Command line::

    python -m orchestration.interop.compliance [--fmu-dir DIR] [FMU ...]

Exit status 0 if every check of every FMU passes, 1 otherwise (each failure named).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]

#: Column order of the table; the last three load the FMU binary (run in workers).
CHECKS = ("fmpy validate", "fmutool -check", "default experiment", "libcosim", "simulate_fmu",
          "FMI semantics")
WORKER_CHECKS = ("libcosim", "simulate_fmu", "FMI semantics")
#: libcosim check: communication step [ns] and number of steps.
LIBCOSIM_STEP_NS = int(60e9)
LIBCOSIM_STEPS = 3
_MARKER = "COMPLIANCE-RESULT "
_WORKER_TIMEOUT_S = 600.0


@dataclass
class CheckResult:
    """Outcome of one check of one FMU.

    Attributes
    ----------
    check : str
        One of :data:`CHECKS`.
    ok : bool
        True if the check passed.
    summary : str
        Short text for the table cell (e.g. ``"300 h at 60 s"``).
    problems : list of str
        What failed, one entry per problem (empty if ``ok``).
    data : dict
        Check-specific numbers for tests (JSON-serialisable): e.g. the default
        experiment's ``start_s``/``stop_s``/``step_s`` [s], libcosim's
        ``n_variables`` and ``time_ns`` [ns], simulate_fmu's ``rows`` and the
        ``first``/``last`` recorded value of every output (SI units).
    """

    check: str
    ok: bool
    summary: str = ""
    problems: list[str] = field(default_factory=list)
    data: dict = field(default_factory=dict)


def _fail(check: str, *problems: str, summary: str = "", **data) -> CheckResult:
    return CheckResult(check, False, summary, [p for p in problems if p], data)


def _duration(seconds: float) -> str:
    """``1080000`` -> ``'300 h'``, ``3600`` -> ``'1 h'``, ``90`` -> ``'90 s'``."""
    if seconds >= 3600 and seconds % 3600 == 0:
        return f"{seconds / 3600:g} h"
    return f"{seconds:g} s"


# ---------------------------------------------------------------------- static checks
def check_static(path: Path) -> list[CheckResult]:
    """fmpy ``validate_fmu`` and ``fmutool -check`` (via :func:`turbineshell.fmu.build.validate`).

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.

    Returns
    -------
    list of CheckResult
        Two results: ``"fmpy validate"`` and ``"fmutool -check"``.
    """
    from turbineshell.fmu.build import validate

    try:
        problems = validate(Path(path))
    except Exception as exc:  # e.g. not a zip file: fmpy raises before reporting problems
        text = f"{type(exc).__name__}: {exc}"
        return [_fail("fmpy validate", text, summary="error"),
                _fail("fmutool -check", "not run: fmpy could not read the FMU",
                      summary="not run")]
    fmpy = [p.removeprefix("fmpy: ") for p in problems if p.startswith("fmpy")]
    tool = [p.removeprefix("fmutool: ") for p in problems if not p.startswith("fmpy")]
    return [
        CheckResult("fmpy validate", not fmpy, "" if not fmpy else f"{len(fmpy)} problems", fmpy),
        CheckResult("fmutool -check", not tool, "" if not tool else f"{len(tool)} problems",
                    tool),
    ]


def check_default_experiment(path: Path) -> CheckResult:
    """The ``<DefaultExperiment>``: present, finite, ``startTime < stopTime``, ``stepSize > 0``
    and a whole number of steps in the duration.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.

    Returns
    -------
    CheckResult
        ``data``: ``start_s``, ``stop_s``, ``step_s`` [s] and ``steps`` when present.
    """
    from fmpy import read_model_description

    name = "default experiment"
    try:
        exp = read_model_description(str(path)).defaultExperiment
    except Exception as exc:
        return _fail(name, f"cannot read modelDescription.xml: {type(exc).__name__}: {exc}",
                     summary="error")
    if exp is None:
        return _fail(name, "no <DefaultExperiment> in modelDescription.xml", summary="missing")
    values = {}
    problems = []
    for attr, key in (("startTime", "start_s"), ("stopTime", "stop_s"), ("stepSize", "step_s")):
        raw = getattr(exp, attr)
        if raw is None:
            problems.append(f"DefaultExperiment has no {attr}")
            continue
        try:
            values[key] = float(raw)
        except ValueError:
            problems.append(f"DefaultExperiment {attr}={raw!r} is not a number")
            continue
        if not math.isfinite(values[key]):
            problems.append(f"DefaultExperiment {attr}={raw!r} is not finite")
    if problems:
        return _fail(name, *problems, summary="incomplete", **values)
    start, stop, step = values["start_s"], values["stop_s"], values["step_s"]
    if not stop > start:
        problems.append(f"stopTime {stop:g} s is not after startTime {start:g} s")
    if not step > 0:
        problems.append(f"stepSize {step:g} s is not positive")
    from turbineshell.core.validation import steps_of

    steps = (stop - start) / step if step > 0 else math.nan
    if step > 0 and stop > start and steps_of(stop - start, step) is None:
        problems.append(f"duration {stop - start:g} s is not a whole number of "
                        f"{step:g} s steps ({steps:.6g})")
    summary = f"{_duration(stop - start)} at {_duration(step)}"
    if problems:
        return _fail(name, *problems, summary=summary, **values)
    return CheckResult(name, True, summary, [], {**values, "steps": round(steps)})


# ---------------------------------------------------------------------- dynamic checks
def check_libcosim(path: Path, steps: int = LIBCOSIM_STEPS) -> CheckResult:
    """Load the FMU in libcosim, compare its variable set with the model description, step.

    Run it in a fresh interpreter (see the module docstring); :func:`run_worker` does.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.
    steps : int
        Communication steps of :data:`LIBCOSIM_STEP_NS` [ns] to run.

    Returns
    -------
    CheckResult
        ``data``: ``n_variables``, ``time_ns`` [ns] reached, ``n_real_outputs``.
    """
    from fmpy import read_model_description
    from libcosimpy import _internal
    from libcosimpy.CosimEnums import (
        CosimVariableCausality,
        CosimVariableType,
        CosimVariableVariability,
    )
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    name = "libcosim"
    log_output_level(CosimLogLevel.WARNING)
    path = Path(path).resolve()
    md = read_model_description(str(path))
    want = {(v.name, v.valueReference, v.type, v.causality, v.variability)
            for v in md.modelVariables}
    execution = CosimExecution.from_step_size(LIBCOSIM_STEP_NS)
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(path),
                                                      instance_name="compliance"))
    if index < 0:
        return _fail(name, f"add_local_slave failed: {_internal.get_last_error_message()}",
                     summary="not loaded")
    variables = list(execution.slave_variables(index))

    def label(enum, value: int) -> str:  # libcosim enum -> the modelDescription spelling
        text = enum(value).name.lower()
        if enum is CosimVariableType:
            return text.capitalize()
        return "calculatedParameter" if text == "calculated_parameter" else text

    got = {(v.name.decode(), v.reference, label(CosimVariableType, v.type),
            label(CosimVariableCausality, v.causality),
            label(CosimVariableVariability, v.variability)) for v in variables}
    problems = [f"only in modelDescription.xml: {v}" for v in sorted(want - got)[:5]]
    problems += [f"only in libcosim: {v}" for v in sorted(got - want)[:5]]
    if want != got:
        problems.insert(0, f"variable sets differ ({len(want - got)} only in the model "
                           f"description, {len(got - want)} only in libcosim)")
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    if not execution.step(steps):
        problems.append(f"step({steps}) failed: {_internal.get_last_error_message()}")
    status = execution.status()
    if status.current_time != steps * LIBCOSIM_STEP_NS:
        problems.append(f"time after {steps} steps is {status.current_time} ns, "
                        f"expected {steps * LIBCOSIM_STEP_NS} ns")
    outputs = [v for v in variables if v.type == CosimVariableType.REAL.value
               and v.causality == CosimVariableCausality.OUTPUT.value]
    if outputs and not problems:
        values = observer.last_real_values(index, [v.reference for v in outputs])
        bad = [v.name.decode() for v, x in zip(outputs, values, strict=True)
               if not math.isfinite(x)]
        if bad:
            problems.append(f"non-finite Real outputs after {steps} steps: {', '.join(bad[:10])}")
    data = {"n_variables": len(variables), "time_ns": int(status.current_time),
            "n_real_outputs": len(outputs)}
    summary = f"{len(variables)} variables, {steps} steps"
    if problems:
        return _fail(name, *problems, summary=summary, **data)
    return CheckResult(name, True, summary, [], data)


def check_simulate(path: Path) -> CheckResult:
    """``fmpy.simulate_fmu(path)`` with the FMU's default experiment, as a user would run it.

    fmpy takes stopTime from the DefaultExperiment and, for co-simulation, a communication
    step of stepSize doubled until at most 1000 intervals remain (1920 s for 300 h at 60 s).
    Run it in a fresh interpreter (see the module docstring); :func:`run_worker` does.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.

    Returns
    -------
    CheckResult
        ``data``: ``rows``, ``t_end_s`` [s], ``first`` and ``last`` (recorded value of
        every output at the first and last row, SI units).
    """
    import numpy as np
    from fmpy import read_model_description, simulate_fmu

    name = "simulate_fmu"
    md = read_model_description(str(path))
    exp = md.defaultExperiment
    try:
        result = simulate_fmu(str(path))
    except Exception as exc:
        return _fail(name, f"simulate_fmu raised {type(exc).__name__}: {exc}", summary="failed")
    problems = []
    names = [n for n in result.dtype.names if n != "time"]
    t_end = float(result["time"][-1])
    stop = float(exp.stopTime) if exp is not None and exp.stopTime is not None else 1.0
    if abs(t_end - stop) > 1e-9 * max(1.0, abs(stop)):
        problems.append(f"result ends at t = {t_end:g} s, stopTime is {stop:g} s")
    bad = [n for n in names if not np.isfinite(result[n].astype(float)).all()]
    if bad:
        problems.append(f"non-finite values recorded for {', '.join(bad[:10])}")
    data = {"rows": len(result), "t_end_s": t_end, "time_s": result["time"].tolist(),
            "first": {n: float(result[n][0]) for n in names},
            "last": {n: float(result[n][-1]) for n in names}}
    summary = f"{len(result)} rows to {_duration(t_end)}"
    if problems:
        return _fail(name, *problems, summary=summary, **data)
    return CheckResult(name, True, summary, [], data)


def check_fmi_semantics(path: Path, steps: int = 3, h: float = 60.0) -> CheckResult:
    """The FMI guard's state machine and time checks, and exact FMU-state replay.

    Run it in a fresh interpreter (:func:`run_worker` does): it frees an instance twice.

    Returns
    -------
    CheckResult
        ``data``: ``refused`` (call -> status of each call that must be refused) and
        ``replayed`` (outputs compared after the restore and after deserialisation).
    """
    import numpy as np

    from orchestration.cosim.fmi import FmuInstance

    name, problems, refused = "FMI semantics", [], {}
    inst = FmuInstance(path, "semantics")
    c = inst.fmu.component

    def call(function, *args):
        return inst.raw(function)(c, *args)

    def expect_error(label, function, *args):
        refused[label] = status = call(function, *args)
        if status != 3:
            problems.append(f"{label}: status {status}, expected 3 (fmi2Error)")

    outputs = [v.name for v in inst.md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    port = inst.port(outputs)

    def run(k0):
        rows = []
        for k in range(k0, k0 + steps):
            inst.do_step(k * h, h)
            rows.append(port.pull().copy())
        return np.array(rows)

    try:
        expect_error("doStep when instantiated", "fmi2DoStep", 0.0, h, 1)
        call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
        call("fmi2EnterInitializationMode")
        expect_error("doStep in initialisation", "fmi2DoStep", 0.0, h, 1)
        call("fmi2ExitInitializationMode")
        inst._initialised = True
        expect_error("doStep h = 0", "fmi2DoStep", 0.0, 0.0, 1)
        expect_error("doStep h = NaN", "fmi2DoStep", 0.0, math.nan, 1)
        expect_error("doStep from t = 2h", "fmi2DoStep", 2 * h, h, 1)
        run(0)
        state = inst.fmu.getFMUstate()
        first = run(steps)
        inst.fmu.setFMUstate(state)
        again = run(steps)
        inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(inst.fmu.serializeFMUstate(state)))
        loaded = run(steps)
        for label, rows in (("after fmi2SetFMUstate", again), ("after deserialising", loaded)):
            if not np.array_equal(rows, first):
                problems.append(f"replay {label} differs from the first run by up to "
                                f"{np.abs(rows - first).max():.3g}")
        call("fmi2Terminate")
        expect_error("doStep after terminate", "fmi2DoStep", 2 * steps * h, h, 1)
        call("fmi2FreeInstance")
        call("fmi2FreeInstance")  # a crash here ends the worker: reported as crashed
        inst._instantiated = inst._initialised = False
    finally:
        inst.close()
    data = {"refused": refused, "replayed": 2 * steps}
    summary = f"{len(refused)} refusals, replay of {steps} steps exact"
    if problems:
        return _fail(name, *problems, summary="wrong", **data)
    return CheckResult(name, True, summary, [], data)


_WORKERS = {"libcosim": check_libcosim, "simulate_fmu": check_simulate,
            "FMI semantics": check_fmi_semantics}


def run_worker(check: str, path: Path) -> CheckResult:
    """Run the dynamic ``check`` of ``path`` in a fresh interpreter and return its result.

    A crash, a timeout or an exception in the worker is a failed check naming it.
    """
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO_ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = [sys.executable, "-m", "orchestration.interop.compliance", "--worker", check, str(path)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO_ROOT,
                              timeout=_WORKER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return _fail(check, f"worker timed out after {_WORKER_TIMEOUT_S:g} s", summary="timeout")
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(_MARKER):
            return CheckResult(**json.loads(line[len(_MARKER):]))
    how = (f"killed by signal {-proc.returncode}" if proc.returncode < 0
           else f"exit status {proc.returncode}")
    tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-12:])
    return _fail(check, f"worker ({' '.join(cmd[1:])}) ended with {how} without a result"
                 + (f":\n{tail}" if tail else ""), summary="crashed")


def _worker_main(check: str, path: str) -> int:
    try:
        result = _WORKERS[check](Path(path))
    except Exception as exc:
        result = _fail(check, f"{type(exc).__name__}: {exc}", summary="error")
    sys.stdout.flush()
    print(_MARKER + json.dumps(asdict(result)), flush=True)
    return 0


# ---------------------------------------------------------------------- all checks
def check_fmu(path: Path) -> list[CheckResult]:
    """Every check of :data:`CHECKS` for one FMU, in table order.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.
    """
    path = Path(path)
    if not path.is_file():
        return [_fail(c, f"{path} does not exist", summary="missing") for c in CHECKS]
    results = check_static(path) + [check_default_experiment(path)]
    results += [run_worker(c, path) for c in WORKER_CHECKS]
    return results


def format_table(reports: dict[str, list[CheckResult]]) -> str:
    """The compliance table (one row per FMU) followed by every failure's problems."""
    header = ["FMU", *CHECKS]
    rows = []
    for fmu, results in reports.items():
        cells = [fmu]
        for r in results:
            cell = "ok" if r.ok else "FAIL"
            cells.append(f"{cell} ({r.summary})" if r.summary else cell)
        rows.append(cells)
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()
             for row in [header, ["-" * w for w in widths], *rows]]
    failures = [(fmu, r) for fmu, results in reports.items() for r in results if not r.ok]
    if failures:
        lines.append("")
        lines.append("failures:")
        for fmu, r in failures:
            for p in r.problems or ["(no detail)"]:
                text = p.replace("\n", "\n      ")
                lines.append(f"  {fmu}: {r.check}: {text}")
    failed = len({fmu for fmu, _ in failures})
    lines.append("")
    lines.append(f"{len(reports)} FMUs checked: "
                 + ("all pass" if not failed else f"{failed} fail ({len(failures)} checks)"))
    return "\n".join(lines)


def main(argv=None) -> int:
    """Check every FMU and print the table; exit status 0 if all pass, 1 otherwise."""
    parser = argparse.ArgumentParser(
        prog="python -m orchestration.interop.compliance",
        description="FMI compliance of the built FMUs: fmpy validate, fmutool -check, "
                    "default experiment, libcosim load and steps, fmpy.simulate_fmu, "
                    "FMI semantics (state machine, time checks, FMU-state replay).",
    )
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="folder of the FMUs (default: the project's build folder, "
                             "build/fmus or $TURBINESHELL_FMU_DIR)")
    parser.add_argument("fmus", nargs="*", type=Path, metavar="FMU",
                        help="check only these .fmu files")
    parser.add_argument("--worker", nargs=2, metavar=("CHECK", "FMU"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        check, path = args.worker
        if check not in _WORKERS:
            parser.error(f"--worker: unknown check {check!r}")
        return _worker_main(check, path)

    if args.fmus:
        paths = list(args.fmus)
    else:
        from orchestration.interop.fmus import FMU_SOURCES, fmu_dir

        folder = (args.fmu_dir or fmu_dir()).resolve()
        paths = sorted(folder.glob("*.fmu"))
        if args.fmu_dir is None:  # the project's folder: all three FMUs must be there
            paths = sorted(set(paths) | {folder / f"{m}.fmu" for _, m in FMU_SOURCES.values()})
        if not paths:
            print(f"error: no .fmu files in {folder} (build them with ./build_fmus.sh)",
                  file=sys.stderr)
            return 1
    reports = {p.name: check_fmu(p) for p in paths}
    print(format_table(reports), flush=True)
    return 0 if all(r.ok for results in reports.values() for r in results) else 1


if __name__ == "__main__":
    from orchestration.process import exit_now

    exit_now(main())  # (no interpreter teardown after FMUs were loaded: see exit_now)
