"""Reliability through the real entry points (issue 13): FMU states with exact replay,
the FMI 2.0 state machine and communication-time checks of the FMI guard, signals in a
Python host and in the command-line tools, and run folders that are complete or marked.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Boolean, fmi2Real, fmi2ValueReference

from orchestration.campaign import load_campaign, plan, stored_chunks
from orchestration.case.study import INCOMPLETE, replaced_atomically, results_folder
from orchestration.cosim.fmi import FmuInstance
from orchestration.interop.fmus import ensure_built
from orchestration.process import Interrupted
from turbineshell.core import ShellParameters
from turbineshell.fmu.build import has_guard

REPO = Path(__file__).resolve().parents[1]
H = 60.0  # communication step [s]
ERROR = 3
HEATER_W = ShellParameters().heater_power_W


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


# ---------------------------------------------------------------------- drivers
def _inputs(name: str, k: int) -> dict:
    """Deterministic, varied inputs of FMU ``name`` at step ``k`` (exercise its state)."""
    if name == "plant":
        return {f"heater_cmd_{z}": bool((k // (2 + z % 3) + z) % 3 == 0) for z in range(1, 21)}
    if name == "controller":
        values = {f"T_zone_{z}": 520.0 + 25.0 * math.sin(k / 7.0 + z) for z in range(1, 21)}
        values |= {f"y_est_{j}": 8e-5 * math.sin(k / 5.0 + j) for j in range(1, 11)}
        values |= {f"T_blanket_{z}": 700.0 for z in range(1, 21)}
        return values
    upper = {f"T_upper_{i}": 600.0 + 10.0 * math.sin(k / 3.0 + i) for i in range(12)}
    return upper | {f"T_lower_{i}": 590.0 + 12.0 * math.cos(k / 4.0 + i) for i in range(12)}


def _power_feedback(inst: FmuInstance, k: int) -> dict:
    """Rated power where the controller's relay is closed, but none in zone 7 from step
    6 on: a heater that fails then, which the controller latches two samples later."""
    cmd = inst.get_values([f"heater_cmd_{z}" for z in range(1, 21)])
    return {f"P_heater_{z}": HEATER_W if cmd[f"heater_cmd_{z}"] and not (z == 7 and k >= 6)
            else 0.0 for z in range(1, 21)}


def _outputs(inst: FmuInstance) -> list[str]:
    return [v.name for v in inst.md.modelVariables if v.causality == "output"]


def _run_steps(inst: FmuInstance, name: str, ks, changes=None) -> np.ndarray:
    """Step ``inst`` through steps ``ks`` and return every output after each step."""
    outputs = _outputs(inst)
    rows = []
    for k in ks:
        values = _inputs(name, k)
        if name == "controller":
            values |= _power_feedback(inst, k)
        inst.set_values(values | (changes or {}).get(k, {}))
        inst.do_step(k * H, H)
        rows.append(list(inst.get_values(outputs).values()))
    return np.array(rows, dtype=float)


def _started(fmus, name: str, label: str, parameters=None) -> FmuInstance:
    inst = FmuInstance(fmus[name], f"{label}-{name}")
    inst.initialize(0.0, None, parameters)
    return inst


def _status(fn, *args) -> int:
    try:
        status = fn(*args)
    except FMICallException as exc:
        return exc.status
    return 0 if status is None else status


# ---------------------------------------------------------------------- FMU state
@pytest.mark.slow
@pytest.mark.parametrize("name", ["plant", "controller", "deflection"])
def test_model_description_advertises_states_and_the_guard_is_installed(fmus, name):
    with FmuInstance(fmus[name], "caps") as inst:
        cs = inst.md.coSimulation
        assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert has_guard(fmus[name])


# a fault injected after the saved point that the rollback must undo
CHANGES = {
    "plant": {8: {"heater_failed_7": True, "contact_resistance_factor_3": 5.0}},
    "controller": {8: {"hysteresis_K": 3.0, "K_5_5": 500.0, "y_desired_5": 1e-4}},
    "deflection": {},
}
#: Parameters at instantiation: the controller's station-by-station loop throughout
#: (the synthetic readings contradict the observer, which flags every zone; the loop
#: under lost authority would then take over and ignore the gain and the desired
#: deflection the what-if changes).
STARTED = {"plant": None, "controller": {"allocation_rate_per_s": 0.0}, "deflection": None}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["plant", "controller", "deflection"])
def test_fmu_state_rollback_and_serialised_state_replay_exactly(fmus, name):
    """Save after 5 steps, go on 10 steps with a fault injected, restore, replay: the
    replay equals an uninterrupted run bit for bit; the state serialised to bytes and
    loaded into a fresh instance continues the same way."""
    reference = _started(fmus, name, "ref", STARTED[name])
    try:
        expected = _run_steps(reference, name, range(15))
    finally:
        reference.close()

    inst = _started(fmus, name, "roll", STARTED[name])
    fresh = FmuInstance(fmus[name], f"fresh-{name}")
    try:
        _run_steps(inst, name, range(5))
        fmu = inst.fmu
        state = fmu.getFMUstate()
        branch = _run_steps(inst, name, range(5, 15), CHANGES[name])
        if CHANGES[name]:
            assert not np.array_equal(branch, expected[5:]), "the what-if branch changed nothing"
        fmu.setFMUstate(state)
        np.testing.assert_array_equal(_run_steps(inst, name, range(5, 15)), expected[5:])
        fmu.setFMUstate(state)  # a state can be restored again
        np.testing.assert_array_equal(_run_steps(inst, name, range(5, 10)), expected[5:10])

        data = fmu.serializeFMUstate(state)
        fmu.freeFMUstate(state)
        loaded = fresh.fmu.deSerializeFMUstate(data)
        fresh.fmu.setFMUstate(loaded)
        fresh._initialised = True  # the restored state is past initialisation
        np.testing.assert_array_equal(_run_steps(fresh, name, range(5, 15)), expected[5:])
        fresh.fmu.freeFMUstate(loaded)
    finally:
        inst.close()
        fresh.close()


@pytest.mark.slow
def test_controller_fault_latch_is_part_of_the_state(fmus):
    """A heater fault latched after the saved point is gone after the rollback (the
    thermocouple check off: the synthetic readings contradict its observer, which would
    take every zone out of the allocation; the rollback test above runs with it on; the
    cutout off: its fail-safe would read the synthetic blankets, which do not rise when
    heated, as failed thermocouples)."""
    inst = _started(fmus, "controller", "latch", {"sensor_check": False,
                                                  "blanket_limit_K": 1.0e4})
    try:
        _run_steps(inst, "controller", range(3))
        state = inst.fmu.getFMUstate()
        _run_steps(inst, "controller", range(3, 12))
        assert inst.get_values(["heater_fault_7"])["heater_fault_7"] == 1
        inst.fmu.setFMUstate(state)
        assert inst.get_values(["heater_fault_7", "fault_time_7"]) == \
            {"heater_fault_7": 0, "fault_time_7": -1.0}
        inst.fmu.freeFMUstate(state)
    finally:
        inst.close()


@pytest.mark.slow
def test_foreign_and_damaged_states_are_refused_with_fmi2error(fmus):
    plant = _started(fmus, "plant", "foreign-p")
    defl = _started(fmus, "deflection", "foreign-d")
    try:
        plant.do_step(0.0, H)
        data = plant.fmu.serializeFMUstate(plant.fmu.getFMUstate())
        bad = bytearray(data)
        bad[0] ^= 0xFF
        assert _status(defl.fmu.deSerializeFMUstate, bytes(bad)) == ERROR
        assert "are not a state serialised by this FMU" in defl.messages[-1]
        assert _status(defl.fmu.deSerializeFMUstate, data[:10]) == ERROR
        assert _status(defl.fmu.deSerializeFMUstate, data) == ERROR  # the plant's state
        assert "the state was serialised by another FMU" in defl.messages[-1]
        own = plant.fmu.getFMUstate()
        assert _status(defl.fmu.setFMUstate, own) == ERROR
        assert "the FMUstate belongs to another FMU" in defl.messages[-1]
        defl.set_values(_inputs("deflection", 0))
        defl.do_step(0.0, H)  # nothing was restored: the estimator goes on from t = 0
        plant.fmu.freeFMUstate(own)
    finally:
        plant.close()
        defl.close()


# ---------------------------------------------------------------------- state machine
@pytest.mark.slow
@pytest.mark.parametrize("name", ["plant", "controller", "deflection"])
def test_bad_step_sizes_and_communication_points_are_refused(fmus, name):
    inst = _started(fmus, name, "time")
    step = inst.raw("fmi2DoStep")
    c = inst.fmu.component
    try:
        inst.set_values(_inputs(name, 0))
        for h, text in [(0.0, "communicationStepSize = 0 s is invalid: must be finite and > 0"),
                        (-60.0, "communicationStepSize = -60 s is invalid"),
                        (math.nan, "communicationStepSize = nan s is invalid"),
                        (math.inf, "communicationStepSize = inf s is invalid")]:
            assert step(c, 0.0, h, 1) == ERROR
            assert text in inst.messages[-1]
        assert step(c, 120.0, H, 1) == ERROR
        assert "currentCommunicationPoint = 120 s, expected 0 s" in inst.messages[-1]
        assert step(c, math.nan, H, 1) == ERROR
        assert step(c, 0.0, H, 1) == 0  # the refusals changed nothing
        assert step(c, H + 1e-9, H, 1) == 0  # within the tolerance (1e-6 of the step)
        assert step(c, 0.0, H, 1) == ERROR  # back in time
        assert "currentCommunicationPoint = 0 s, expected 120.000000001 s" in inst.messages[-1]
        assert "fmi2SetFMUstate" in inst.messages[-1]
    finally:
        inst.close()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["plant", "controller", "deflection"])
def test_calls_out_of_the_state_machine_are_refused(fmus, name):
    """Each call outside the FMI 2.0 co-simulation state table answers fmi2Error with a
    message naming the call and the state, and changes nothing."""
    inst = FmuInstance(fmus[name], f"sm-{name}")
    c = inst.fmu.component

    def call(function, *args):
        return inst.raw(function)(c, *args)

    def refused(function, state, *args):
        assert call(function, *args) == ERROR, function
        assert f"{function} is not allowed in state {state}" in inst.messages[-1]

    first = next(iter(_inputs(name, 0)))
    kind = inst.variables[first].type
    ctype = {"Boolean": fmi2Boolean, "Real": fmi2Real}[kind]
    refs = (fmi2ValueReference * 1)(inst.value_reference(first))
    one_value = (ctype * 1)(_inputs(name, 0)[first])
    try:
        refused("fmi2DoStep", "Instantiated", 0.0, H, 1)
        refused("fmi2ExitInitializationMode", "Instantiated")
        refused("fmi2GetReal", "Instantiated", refs, 1, (fmi2Real * 1)())
        assert call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0) == 0
        assert call("fmi2EnterInitializationMode") == 0
        refused("fmi2DoStep", "Initialization Mode", 0.0, H, 1)
        refused("fmi2SetupExperiment", "Initialization Mode", 0, 0.0, 0.0, 0, 0.0)
        refused("fmi2Terminate", "Initialization Mode")
        assert call("fmi2ExitInitializationMode") == 0
        inst._initialised = True
        inst.set_values(_inputs(name, 0))
        assert call("fmi2DoStep", 0.0, H, 1) == 0
        refused("fmi2EnterInitializationMode", "stepComplete")
        assert call("fmi2Terminate") == 0
        out = _outputs(inst)[0]
        before = inst.get_values([out])  # FMI 2.0 allows the getters after terminate
        refused("fmi2DoStep", "Terminated", H, H, 1)
        refused(f"fmi2Set{kind}", "Terminated", refs, 1, one_value)
        refused("fmi2Terminate", "Terminated")
        assert inst.get_values([out]) == before
        assert call("fmi2Reset") == 0  # back to Instantiated: a new run may start
        inst._initialised = False
        refused("fmi2DoStep", "Instantiated", 0.0, H, 1)
    finally:
        inst.close()


@pytest.mark.slow
def test_double_free_and_calls_on_a_freed_instance_are_harmless(fmus, tmp_path):
    """In a fresh process (a crash must not take pytest down): freeInstance twice, then a
    doStep and a getReal on the freed handle answer fmi2Error; the process exits 0."""
    script = tmp_path / "double_free.py"
    script.write_text(textwrap.dedent("""
        import json, os, sys
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference
        from orchestration.cosim.fmi import FmuInstance
        for name, path in json.loads(sys.argv[1]).items():
            inst = FmuInstance(path, "df-" + name)
            inst.initialize()
            fmu, c = inst.fmu, inst.fmu.component
            fmu.fmi2Terminate(c)
            fmu.fmi2FreeInstance(c)
            fmu.fmi2FreeInstance(c)
            statuses = [fmu.dll.fmi2DoStep(c, 0.0, 60.0, 1),
                        fmu.dll.fmi2GetReal(c, (fmi2ValueReference * 1)(0), 1, (fmi2Real * 1)())]
            print(name, statuses)
        sys.stdout.flush()
        os._exit(0)
    """))
    paths = json.dumps({k: str(v) for k, v in fmus.items()})
    proc = subprocess.run([sys.executable, str(script), paths], capture_output=True,
                          text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.split("\n")
    for name in ("plant", "controller", "deflection"):
        assert f"{name} [3, 3]" in lines, proc.stdout


# ---------------------------------------------------------------------- signals
HOST_SCRIPT = """
import math, os, random, signal, sys, threading, time
from fmpy.fmi2 import fmi2LastSuccessfulTime
from orchestration.campaign import load_campaign, plan, stored_chunks
from orchestration.cosim.fmi import FmuInstance
import turbineshell.fmu.glue as glue

H, N_MIN, SIGNALS = 60.0, {steps}, {signals}

def command(k):
    return [bool((k // (2 + z % 3) + z) % 3 == 0) for z in range(1, 21)]

def run(pestered, n_steps=None):
    # step until N_MIN steps are done and, if pestered, every signal was sent and
    # handled (or exactly n_steps); the outputs, steps, interrupts caught, FMI errors
    inst = FmuInstance(sys.argv[1], "host-" + str(pestered))
    inst.initialize()
    port = inst.port([f"heater_cmd_{{z}}" for z in range(1, 21)], "Boolean")
    out = inst.port(["T_zone_7", "E_heater", "T_blanket_max"], "Real")
    ack, stop, caught, errors = threading.Event(), threading.Event(), [0], []
    ack.set()

    def pester():  # one SIGINT at a time, the next once the host has handled it
        time.sleep(0.05)  # let the host reach its loop first
        for _ in range(SIGNALS):
            ack.wait()
            ack.clear()
            if stop.is_set():
                return
            time.sleep(random.uniform(0.0, 0.002))
            os.kill(os.getpid(), signal.SIGINT)
        ack.wait()  # alive until the last one was handled

    def handled():
        caught[0] += 1
        t = inst.fmu.getRealStatus(fmi2LastSuccessfulTime)  # the FMU's clock: steps done
        ack.set()
        return 0 if math.isnan(t) else round(t / H)

    thread = threading.Thread(target=pester, daemon=True)
    if pestered:
        thread.start()
    def more(k):
        if n_steps is not None:
            return k < n_steps
        return k < N_MIN or (pestered and thread.is_alive())

    k = 0
    while more(k):
        try:
            port.push(command(k))
            inst.do_step(k * H, H)
            k += 1
        except KeyboardInterrupt:
            k = handled()
        except Exception as err:  # an FMI error: what must never come of an interrupt
            errors.append(repr(err))
            break
    stop.set()
    ack.set()
    while thread.is_alive():
        try:
            thread.join()
        except KeyboardInterrupt:
            handled()
    values = out.pull().tolist()
    inst.close()
    return values, k, caught[0], errors

random.seed(1)
loud, steps, caught, errors = run(True)
quiet, _, _, _ = run(False, n_steps=steps)
print({{"equal": quiet == loud, "steps": steps, "caught": caught,
       "held": glue._Deferring.held, "errors": errors}})
sys.stdout.flush()
os._exit(0)
"""


@pytest.mark.slow
def test_sigint_in_a_python_host_never_becomes_an_fmi_error(fmus, tmp_path):
    """An fmpy host under 200 SIGINTs, 0-2 ms apart: every one reaches the host's own
    code as KeyboardInterrupt, some after being held back while the FMU's Python code
    ran; no FMI call fails and the results equal an undisturbed run of as many steps."""
    script = tmp_path / "host.py"
    script.write_text(HOST_SCRIPT.format(steps=5000, signals=200))
    proc = subprocess.run([sys.executable, str(script), str(fmus["plant"])], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = eval(proc.stdout.strip().splitlines()[-1])  # noqa: S307 - our own dict literal
    assert result["errors"] == []
    assert result["caught"] == 200  # every signal reached the host's own code
    assert result["held"] > 0, "no interrupt landed inside the FMU: the test proved nothing"
    assert result["equal"]


def _interrupt(command, signum, ready, timeout=300):
    """Start ``command``, send ``signum`` once ``ready()`` is true; return the process,
    its output and the seconds from the signal to its end."""
    proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + timeout
        while not ready() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, ("ended before the signal", proc.communicate())
        sent = time.monotonic()
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
        return proc, stdout, stderr, time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.slow
@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_run_py_stops_on_a_signal_with_its_status_and_writes_nothing(fmus, tmp_path, signum,
                                                                   status):
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc, _, stderr, after = _interrupt(
        [sys.executable, "orchestration/run.py", "--fault", "stuck_on:7", "--duration", "3000h",
         "--no-progress", "--out", str(out)], signum, lambda: time.monotonic() - t0 > 4.0)
    assert proc.returncode == status, stderr
    name = signal.Signals(signum).name
    assert stderr.strip().splitlines() == [f"run.py: interrupted by {name}; nothing was written"]
    assert not out.exists()
    assert after < 5.0  # it did not run on: the whole run takes over 30 s (timed: benchmarks)


def test_an_interrupt_while_writing_leaves_the_folder_marked_incomplete(tmp_path):
    folder = tmp_path / "case"
    folder.mkdir()
    (folder / "summary.json").write_text("{}")  # an earlier complete run
    with pytest.raises(Interrupted) as stop:
        with results_folder(folder):
            (folder / "timeseries.csv").write_text("time_s\n0\n")
            raise Interrupted(signal.SIGINT)
    assert stop.value.incomplete == folder and stop.value.status == 130
    assert (folder / INCOMPLETE).is_file() and not (folder / "summary.json").exists()
    with results_folder(folder):
        with replaced_atomically(folder / "summary.json") as tmp:
            tmp.write_text(json.dumps({"ok": True}))
    assert not (folder / INCOMPLETE).exists()
    assert json.loads((folder / "summary.json").read_text()) == {"ok": True}
    assert sorted(p.name for p in folder.iterdir()) == ["summary.json", "timeseries.csv"]


CAMPAIGN = """
[campaign]
name = "signal"
seed = 5
draws = 10
duration_h = 300
step_s = 60

[[row]]
name = "1 failed"
kind = "failed"
k = 1
"""


@pytest.mark.slow
@pytest.mark.parametrize("signum, status, scheduler", [(signal.SIGINT, 130, "none"),
                                                       (signal.SIGTERM, 143, "none"),
                                                       (signal.SIGINT, 130, "local")])
def test_campaign_stops_on_a_signal_mid_chunk_and_resumes(tmp_path, signum, status,
                                                         scheduler):
    """The signal comes while a chunk runs: the process leaves without waiting for it
    (sooner than a chunk takes), keeps the chunks stored before, leaves no worker
    process behind, and the same command then completes the campaign."""
    import psutil

    toml = tmp_path / "signal.toml"
    toml.write_text(CAMPAIGN)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "orchestration.campaign", "run", str(toml), "--out", str(out),
               "--chunk-size", "50", "--no-progress", "--no-report", "--scheduler", scheduler]
    db = out / "campaign.sqlite"
    proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    family = set()  # the campaign's process tree, seen while it runs
    try:
        while len(stored_chunks(db)) < 1 and proc.poll() is None:
            with contextlib.suppress(psutil.Error):
                family |= {c.pid for c in psutil.Process(proc.pid).children(recursive=True)}
            time.sleep(0.02)
        assert proc.poll() is None, ("ended before the signal", proc.communicate())
        sent = time.monotonic()
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=60)
        after = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == status, stderr
    name = signal.Signals(signum).name
    assert stderr.strip().splitlines() == [
        f"campaign.py: interrupted by {name}; the chunks stored so far are kept, run the same "
        "command again to resume"]
    stored = stored_chunks(db)
    total = len(plan(load_campaign(toml), 50))
    assert 1 <= len(stored) < total
    assert after < min(row[3] for row in stored), "it waited for a running chunk"
    con = sqlite3.connect(db)
    try:  # whole chunks only
        assert con.execute("SELECT COUNT(*) FROM scenarios").fetchone()[0] == \
            sum(stop - start for _, start, stop, _ in stored)
    finally:
        con.close()
    deadline = time.monotonic() + 10
    while any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
              for p in family) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in family if psutil.pid_exists(p)
                and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
    resumed = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"({len(stored)} chunks already done)" in resumed.stdout
    assert len(stored_chunks(db)) == total
