"""Hardening of the FMI guard (src/turbineshell/fmu/guard/fmi2_guard.c), through fmpy:
the GUID and the resource location checked at fmi2Instantiate (resources/guard.txt),
the serialised FMU-state header (format version, phase, time), states the Python side
refuses (the "TSREFUSED" protocol, with a stand-in slave), and the longest step.

Instantiations that used to crash the process (SIGSEGV inside pythonfmu) run in a
fresh process, so that a regression fails a test instead of taking pytest down.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zipfile
from ctypes import byref
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2FMUstate

from orchestration.cosim import fmi
from orchestration.cosim.fmi import FmuCallError, FmuInstance
from orchestration.interop.fmus import ensure_built
from turbineshell.fmu import build
from turbineshell.fmu.glue import MAX_STEP_S

#: The FMI guard: built FMUs under fmpy, FMUs built with pythonfmu, the guard built by gcc.
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
H = 60.0
OK, ERROR = 0, 3
HEADER = 40  # the guard's serialised-state header [bytes]
# the guard's phases (Phase in fmi2_guard.c)
INSTANTIATED, INITIALIZATION, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR_PHASE, FATAL = (
    1 << k for k in range(7))
REFUSED_PREFIX = b"TSREFUSED\n"


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


def _fnv1a(text: str) -> int:
    h = 1469598103934665603
    for byte in text.encode():
        h = ((h ^ byte) * 1099511628211) % 2**64
    return h


def _status(fn, *args) -> int:
    try:
        status = fn(*args)
    except FMICallException as exc:
        return exc.status
    return 0 if status is None or not isinstance(status, int) else status


def _estimator_inputs(k: int) -> dict:
    upper = {f"T_upper_{i}": 600.0 + 10.0 * math.sin(k / 3.0 + i) for i in range(12)}
    return upper | {f"T_lower_{i}": 590.0 + 12.0 * math.cos(k / 4.0 + i) for i in range(12)}


def _started(path: Path, label: str) -> FmuInstance:
    inst = FmuInstance(path, label)
    inst.initialize()
    return inst


def _header(data: bytes) -> dict:
    magic = data[:4]
    version, phase, reserved, time, size, model = struct.unpack_from("<IIIdQQ", data, 4)
    return {"magic": magic, "version": version, "phase": phase, "reserved": reserved,
            "time": time, "size": size, "model": model}


def _with(data: bytes, **fields) -> bytes:
    """``data`` with header fields replaced (see _header)."""
    h = _header(data) | fields
    return (h["magic"] + struct.pack("<IIIdQQ", h["version"], h["phase"], h["reserved"],
                                     h["time"], h["size"], h["model"]) + data[HEADER:])


def _deserialize_raw(inst: FmuInstance, data: bytes):
    """fmi2DeSerializeFMUstate into a state variable holding a sentinel: (status, state)."""
    state = fmi2FMUstate(0x5EED)
    buf = (ctypes.c_char * len(data)).from_buffer_copy(data) if data else None
    status = inst.raw("fmi2DeSerializeFMUstate")(inst.fmu.component, buf, len(data), byref(state))
    return status, state.value


# ---------------------------------------------------------------------- guard.txt
def _guard_txt(fmu: Path) -> dict:
    with zipfile.ZipFile(fmu) as z:
        text = z.read(build.GUARD_SETTINGS).decode()
        names = z.namelist()
    lines = [line for line in text.splitlines() if line and not line.startswith("#")]
    pairs = [line.split("=", 1) for line in lines]
    return {"guid": [v for k, v in pairs if k == "guid"],
            "max_step_s": [v for k, v in pairs if k == "max_step_s"],
            "require": [v for k, v in pairs if k == "require"], "names": names, "text": text}


@pytest.mark.parametrize("name", ["plant", "controller", "deflection"])
def test_guard_txt_records_the_guid_the_step_limit_and_the_resources(fmus, name):
    md = read_model_description(str(fmus[name]))
    g = _guard_txt(fmus[name])
    assert g["guid"] == [md.guid]
    assert [float(v) for v in g["max_step_s"]] == [MAX_STEP_S]
    script = next(n for n in g["names"] if n.startswith("resources/") and n.count("/") == 1
                  and n.endswith(".py"))
    assert sorted(g["require"]) == sorted(
        ["pythonfmu/", "slavemodule.txt", "turbineshell/", script[len("resources/"):]])
    assert g["names"].count(build.GUARD_SETTINGS) == 1


def test_install_guard_is_idempotent_and_rewrites_guard_txt(fmus, tmp_path):
    copy = tmp_path / "again.fmu"
    shutil.copy(fmus["deflection"], copy)
    before = _guard_txt(copy)
    assert build.install_guard(copy)
    after = _guard_txt(copy)
    assert after["text"] == before["text"]
    assert after["names"] == before["names"]


# ---------------------------------------------------------------------- fmi2Instantiate
INSTANTIATE_SCRIPT = r"""
import json, os, shutil, sys
from ctypes import byref
from pathlib import Path
from urllib.parse import quote
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from orchestration.cosim import fmi

fmu, root, cases = sys.argv[1], Path(sys.argv[2]), json.loads(sys.argv[3])
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]

def inputs(k):
    import math
    upper = {f"T_upper_{i}": 600.0 + 10.0 * math.sin(k / 3.0 + i) for i in range(12)}
    return upper | {f"T_lower_{i}": 590.0 + 12.0 * math.cos(k / 4.0 + i) for i in range(12)}

for i, case in enumerate(cases):
    folder = root / f"{i}" / case["folder"]
    folder.mkdir(parents=True)
    extract(fmu, str(folder))
    res = folder / "resources"
    mutate = case.get("mutate", "")
    if mutate == "no resources":
        shutil.rmtree(res)
    elif mutate == "empty resources":
        shutil.rmtree(res)
        res.mkdir()
    elif mutate.startswith("remove "):
        target = res / mutate[len("remove "):]
        shutil.rmtree(target) if target.is_dir() else target.unlink()
    elif mutate.startswith("guard.txt "):  # "guard.txt KEY=VALUE" (VALUE '-': drop the line)
        key, value = mutate[len("guard.txt "):].split("=", 1)
        lines = [l for l in (res / "guard.txt").read_text().splitlines()
                 if not l.startswith(key + "=")]
        if value != "-":
            lines.append(f"{key}={value}")
        (res / "guard.txt").write_text("\n".join(lines) + "\n")
    uri = case.get("uri", "fmpy")
    forms = {"fmpy": res.as_uri(), "file:/": "file:" + quote(str(res)),
             "localhost": "file://LocalHost" + quote(str(res)), "raw": "file://" + str(res),
             "upper": "FILE://" + quote(str(res)) + "/", "null": None}
    uri = forms.get(uri, uri.replace("{res}", str(res)) if uri else uri)
    name = f"case{i}"
    messages = []
    fmi.add_log_sink(name, lambda status, text, m=messages: m.append(text))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(folder),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    slave.callbacks = fmi.shared_callbacks()
    guid = case.get("guid", md.guid)
    c = slave.fmi2Instantiate(name.encode(), 1, None if guid is None else guid.encode(),
                              None if uri is None else uri.encode(), byref(slave.callbacks),
                              0, 0)  # loggingOn off: refusals are logged all the same
    values = None
    if c:
        slave.component = c
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        for k in range(3):
            values = inputs(k)
            slave.setReal([vr[n] for n in values], list(values.values()))
            slave.doStep(k * 60.0, 60.0)
        values = slave.getReal(outputs)
        slave.terminate()
        slave.freeInstance()
    print(json.dumps({"ok": bool(c), "uri": uri, "messages": messages, "outputs": values}),
          flush=True)
sys.stdout.flush()
os._exit(0)
"""

WORKING = [  # (folder, URI form, mutation): each runs, and equals the plain folder's run
    ("plain", "fmpy", ""),
    ("caf\u00e9", "fmpy", ""),
    ("100%", "fmpy", ""),
    ("a%25b", "fmpy", ""),  # a literal "%25" in the folder name
    ("a#b", "fmpy", ""),
    ("with space", "fmpy", ""),
    ("all \u00e9 % # ?; x", "fmpy", ""),
    ("plain", "file:/", ""),
    ("plain", "localhost", ""),
    ("plain", "upper", ""),
    ("raw caf\u00e9 #", "raw", ""),  # a host that does not percent-encode (the C host)
]
NULL = "<NULL>"  # a guid passed as a NULL pointer
REFUSED = [  # (folder, URI form, mutation, guid (None: the FMU's), words the message must hold)
    ("plain", "fmpy", "no resources", None, ["plain/resources (fmuResourceLocation 'file:///",
                                             "does not exist"]),
    ("plain", "fmpy", "empty resources", None, ["resources (fmuResourceLocation", "is empty"]),
    ("caf\u00e9 #", "fmpy", "no resources", None,
     ["caf\u00e9 #/resources (fmuResourceLocation", "caf%C3%A9%20%23/resources')",
      "does not exist"]),
    ("plain", "fmpy", "remove guard.txt", None, ["guard.txt (No such file or directory)"]),
    ("plain", "fmpy", "remove turbineshell", None, ["the folder", "resources/turbineshell/ is "
                                                     "missing"]),
    ("plain", "fmpy", "remove pythonfmu", None, ["pythonfmu/ is missing"]),
    ("plain", "fmpy", "remove slavemodule.txt", None, ["slavemodule.txt is missing"]),
    ("plain", "fmpy", "remove shell_deflection_estimator.py", None,
     ["shell_deflection_estimator.py is missing"]),
    ("plain", "fmpy", "guard.txt guid=-", None, ["has no guid= line"]),
    ("plain", "fmpy", "guard.txt max_step_s=nan", None, ["max_step_s = 'nan' is not a finite"]),
    ("plain", "fmpy", "guard.txt max_step_s=0", None, ["max_step_s = '0' is not a finite"]),
    ("plain", "fmpy", "guard.txt require=../x", None, ["require=../x is not a top-level"]),
    ("plain", "fmpy", "", "{0-another-guid}",
     ["fmuGUID '{0-another-guid}' is not this FMU's GUID '"]),
    ("plain", "fmpy", "", NULL, ["fmuGUID '(NULL)' is not this FMU's GUID"]),
    ("plain", "http://example.com/resources", "", None, ["'http://example.com/resources' is not "
                                                          "a file URI"]),
    ("plain", "file://otherhost{res}", "", None, ["host 'otherhost'"]),
    ("plain", "file:resources", "", None, ["is not an absolute file URI"]),
    ("plain", "null", "", None, ["fmuResourceLocation is NULL"]),
    ("plain", "file://{res}%zz", "", None, ["invalid percent-escape '%zz'", "written %25"]),
    ("plain", "file://{res}%4", "", None, ["invalid percent-escape '%4'"]),
    ("plain", "file://{res}%00", "", None, ["%00 (a NUL byte)"]),
    ("plain", "file://{res}%FF", "", None, ["not valid UTF-8"]),
    ("a%20b", "fmpy", "", None, ["holds the characters \"%20\"", "reads as a space"]),
]


@pytest.fixture(scope="module")
def instantiations(fmus, tmp_path_factory):
    """Every WORKING and REFUSED case instantiated in one fresh process: its results."""
    root = tmp_path_factory.mktemp("unzip")
    cases = [{"folder": f, "uri": u, "mutate": m} for f, u, m in WORKING]
    for folder, uri, mutate, guid, _ in REFUSED:
        case = {"folder": folder, "uri": uri, "mutate": mutate}
        if guid is not None:
            case["guid"] = None if guid == NULL else guid
        cases.append(case)
    script = root / "instantiate.py"
    script.write_text(INSTANTIATE_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(fmus["deflection"]), str(root),
                           json.dumps(cases)], capture_output=True, text=True, cwd=REPO,
                          timeout=600)
    results = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 0 and len(results) == len(cases), (
        f"exit {proc.returncode} after {len(results)} of {len(cases)} cases "
        f"(next: {cases[len(results)] if len(results) < len(cases) else None}):\n"
        f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return results


@pytest.mark.parametrize("k", range(len(WORKING)), ids=[f"{f}|{u}" for f, u, _ in WORKING])
def test_resource_locations_that_work_give_the_plain_folders_results(instantiations, k):
    result, plain = instantiations[k], instantiations[0]
    assert result["ok"], result
    assert result["messages"] == [], result
    assert result["outputs"] == plain["outputs"] and plain["outputs"]


@pytest.mark.parametrize("k", range(len(REFUSED)),
                         ids=[f"{f}|{u}|{m}|{g}" for f, u, m, g, _ in REFUSED])
def test_unusable_resource_locations_and_guids_are_refused_with_a_message(instantiations, k):
    words = REFUSED[k][4]
    result = instantiations[len(WORKING) + k]
    assert not result["ok"], result
    assert len(result["messages"]) == 1, result
    message = result["messages"][0]
    assert message.startswith("fmi2Instantiate: ") and message.endswith(
        "; instantiation refused"), message
    for word in words:
        assert word in message, message


def test_a_wrong_guid_names_both_guids(instantiations, fmus):
    md = read_model_description(str(fmus["deflection"]))
    k = next(i for i, case in enumerate(REFUSED) if case[3] == "{0-another-guid}")
    message = instantiations[len(WORKING) + k]["messages"][0]
    assert f"fmuGUID '{{0-another-guid}}' is not this FMU's GUID '{md.guid}'" in message


def test_run_py_with_a_non_ascii_tmpdir_runs_and_leaves_no_unzip_folder(fmus, tmp_path):
    """The reproduction of the issue: a TMPDIR named with an accent used to end run.py
    with SIGSEGV (exit 139) in fmi2Instantiate."""
    tmp = tmp_path / "\u00e9 #%"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    cmd = [sys.executable, "orchestration/run.py", "--duration", "1h", "--no-plots",
           "--no-progress"]
    odd = subprocess.run(cmd + ["--out", str(tmp_path / "odd")], capture_output=True,
                         text=True, cwd=REPO, env=env, timeout=600)
    assert odd.returncode == 0, odd.stderr[-3000:]
    assert list(tmp.iterdir()) == []  # the unzip folders are gone
    plain = subprocess.run(cmd + ["--out", str(tmp_path / "plain")], capture_output=True,
                           text=True, cwd=REPO, timeout=600)
    assert plain.returncode == 0, plain.stderr[-3000:]
    assert (tmp_path / "odd" / "timeseries.csv").read_bytes() == \
        (tmp_path / "plain" / "timeseries.csv").read_bytes()


def _fmu_with_guard_txt(fmu: Path, out: Path, **changes) -> Path:
    """A copy of ``fmu`` whose resources/guard.txt has ``changes`` (None: no guard.txt)."""
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == build.GUARD_SETTINGS:
                if changes.get("drop"):
                    continue
                lines = [line for line in data.decode().splitlines()
                         if line.split("=", 1)[0] not in changes]
                lines += [f"{k}={v}" for k, v in changes.items()]
                data = ("\n".join(lines) + "\n").encode()
            zout.writestr(info, data)
    return out


def test_fmu_instance_removes_its_unzip_folder_when_instantiation_fails(fmus, tmp_path,
                                                                         monkeypatch):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    other = _fmu_with_guard_txt(fmus["deflection"], tmp_path / "other.fmu", guid="{another}")
    with pytest.raises(FmuCallError) as err:
        FmuInstance(other, "refused-guid")
    assert "fmi2Instantiate" in str(err.value)
    assert "fmuGUID '" in str(err.value) and "is not this FMU's GUID '{another}'" in str(err.value)
    assert list(tmp.iterdir()) == []
    assert "refused-guid" not in fmi._SINKS

    with _started(fmus["deflection"], "dup") as first:  # a second instance of one name
        with pytest.raises(ValueError, match="already open"):
            FmuInstance(fmus["deflection"], "dup")
        assert len(list(tmp.iterdir())) == 1  # only the first instance's folder
        assert "dup" in fmi._SINKS  # and its log route is kept
        first.set_values(_estimator_inputs(0))
        first.do_step(0.0, H)
    assert list(tmp.iterdir()) == []


# ---------------------------------------------------------------------- FMU states
@pytest.fixture
def estimator(fmus):
    inst = _started(fmus["deflection"], "state-est")
    inst.set_values(_estimator_inputs(0))
    inst.do_step(0.0, H)
    yield inst
    inst.close()


def _serialised(inst: FmuInstance) -> bytes:
    state = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    return bytes(data)


def test_the_state_header_carries_magic_version_phase_time_size_and_guid_hash(estimator):
    data = _serialised(estimator)
    assert _header(data) == {"magic": b"TSGS", "version": 2, "phase": STEP_COMPLETE,
                             "reserved": 0, "time": H, "size": len(data) - HEADER,
                             "model": _fnv1a(estimator.md.guid)}
    state = estimator.fmu.deSerializeFMUstate(data)  # and it is read back
    estimator.fmu.setFMUstate(state)
    estimator.fmu.freeFMUstate(state)
    estimator.do_step(H, H)


FORGED_PHASES = [0, 0xFFFFFFFF, FATAL, INSTANTIATED | STEP_COMPLETE, 0x3F, 1 << 7, 1 << 31,
                 STEP_COMPLETE | ERROR_PHASE]


@pytest.mark.parametrize("phase", FORGED_PHASES, ids=[f"0x{p:x}" for p in FORGED_PHASES])
def test_a_forged_phase_is_refused_and_the_instance_keeps_its_state(estimator, phase):
    """A phase word with every bit set used to let fmi2SetupExperiment and
    fmi2EnterInitializationMode succeed on a running instance."""
    forged = _with(_serialised(estimator), phase=phase)
    status, state = _deserialize_raw(estimator, forged)
    assert (status, state) == (ERROR, 0x5EED)  # *FMUstate unchanged
    assert f"the state's phase word 0x{phase:08x} is not one of the phases" in \
        estimator.messages[-1]
    c = estimator.fmu.component
    assert estimator.raw("fmi2SetupExperiment")(c, 0, 0.0, 0.0, 0, 0.0) == ERROR
    assert "fmi2SetupExperiment is not allowed in state stepComplete" in estimator.messages[-1]
    assert estimator.raw("fmi2EnterInitializationMode")(c) == ERROR
    estimator.set_values(_estimator_inputs(1))
    estimator.do_step(H, H)


@pytest.mark.parametrize("phase", [INSTANTIATED, INITIALIZATION, STEP_COMPLETE, STEP_FAILED,
                                   TERMINATED, ERROR_PHASE])
def test_each_single_phase_a_state_can_be_taken_in_is_accepted(estimator, phase):
    status, state = _deserialize_raw(estimator, _with(_serialised(estimator), phase=phase))
    assert status == OK and state not in (0, 0x5EED, None)
    assert estimator.raw("fmi2FreeFMUstate")(estimator.fmu.component,
                                             byref(fmi2FMUstate(state))) == OK


def test_a_restored_error_state_leaves_the_instance_in_error_until_reset(estimator):
    """The decision on Error: accepted (a state may be taken in Error), and restoring it
    unlocks nothing: the instance is in Error, where doStep is refused."""
    good = estimator.fmu.getFMUstate()
    state = estimator.fmu.deSerializeFMUstate(_with(_serialised(estimator), phase=ERROR_PHASE))
    estimator.fmu.setFMUstate(state)
    c = estimator.fmu.component
    assert estimator.raw("fmi2DoStep")(c, H, H, 1) == ERROR
    assert "fmi2DoStep is not allowed in state Error" in estimator.messages[-1]
    estimator.fmu.setFMUstate(good)  # a good state recovers the instance
    estimator.do_step(H, H)
    estimator.fmu.freeFMUstate(state)
    estimator.fmu.freeFMUstate(good)


@pytest.mark.parametrize("time", [math.nan, math.inf, -math.inf])
def test_a_non_finite_state_time_is_refused(estimator, time):
    status, state = _deserialize_raw(estimator, _with(_serialised(estimator), time=time))
    assert (status, state) == (ERROR, 0x5EED)
    assert "the state's communication time" in estimator.messages[-1]
    assert "is not finite" in estimator.messages[-1]


def _format_1(data: bytes) -> bytes:
    """``data`` as the previous build serialised it: a 32-byte header, magic "TSG1"."""
    h = _header(data)
    return struct.pack("<IIdQQ", 0x54534731, h["phase"], h["time"], h["size"],
                       h["model"]) + data[HEADER:]


def test_a_state_of_an_older_or_newer_format_is_refused_by_version(estimator):
    data = _serialised(estimator)
    for forged, text in [
            (_format_1(data), "serialised by an older build of this FMU (state format "
                              "version 1); this build reads format version 2 only"),
            (_with(data, version=1), "format version 1, serialised by an older build"),
            (_with(data, version=3), "format version 3, serialised by a newer build"),
            (_format_1(data)[:12], "older build of this FMU (state format version 1)")]:
        status, state = _deserialize_raw(estimator, forged)
        assert (status, state) == (ERROR, 0x5EED), text
        assert text in estimator.messages[-1]


def test_damaged_truncated_and_foreign_states_are_refused(estimator, fmus):
    data = _serialised(estimator)
    cases = [
        (b"", "0 bytes are not a state serialised by this FMU (no state header)"),
        (b"TSGS", "4 bytes are not a state serialised by this FMU (no state header)"),
        (b"XSGS" + data[4:], "are not a state serialised by this FMU (no state header)"),
        (data[:HEADER - 1], f"{HEADER - 1} bytes are not a state serialised by this FMU "
                            f"(truncated: the header alone is {HEADER} bytes)"),
        (data[:HEADER], "the header announces"),
        (data[:-1], "truncated, extended or damaged"),
        (data + b"\0", "truncated, extended or damaged"),
        (_with(data, reserved=1), "reserved word 1"),
        (_with(data, size=2**64 - 1), "truncated, extended or damaged"),
        (_with(data, model=_fnv1a(estimator.md.guid) ^ 1),
         "the state was serialised by another FMU (another GUID)"),
    ]
    for forged, text in cases:
        status, state = _deserialize_raw(estimator, forged)
        assert (status, state) == (ERROR, 0x5EED), text
        assert text in estimator.messages[-1], (text, estimator.messages[-1])
    plant = _started(fmus["plant"], "state-plant")  # a real state of another FMU
    try:
        status, _ = _deserialize_raw(estimator, _serialised(plant))
        assert status == ERROR and "another FMU (another GUID)" in estimator.messages[-1]
    finally:
        plant.close()
    estimator.set_values(_estimator_inputs(1))
    estimator.do_step(H, H)  # nothing changed


# ---------------------------------------------------------------------- TSREFUSED protocol
STAND_IN = '''
"""Stand-in slave for the guard's refusal protocol (tests/test_guard_hardening.py)."""

import json

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class RefusingStandIn(Fmi2Slave):
    """x grows by each step; inner state bytes starting with REFUSE: are refused, the
    refusal marker serialising to b"TSREFUSED\\\\n" and the reason, as the glue does."""

    description = "Stand-in slave that refuses inner state bytes"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x = 0.0
        self.register_variable(Real("x", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.x += step_size
        return True

    def _get_fmu_state(self):
        return {"x": self.x}

    def _set_fmu_state(self, state):
        self.x = state["x"]

    @staticmethod
    def _fmu_state_to_bytes(state):
        if isinstance(state, list):  # the marker of refused bytes
            return b"TSREFUSED\\n" + state[1].encode("utf-8")
        return json.dumps(state).encode()

    @staticmethod
    def _fmu_state_from_bytes(data):
        if data.startswith(b"REFUSE:"):
            return ["refused", data[len(b"REFUSE:"):].decode("utf-8")]
        return json.loads(data)
'''


@pytest.fixture(scope="module")
def stand_in(tmp_path_factory):
    """A guarded FMU of the stand-in slave, unzipped, and a factory of started instances."""
    root = tmp_path_factory.mktemp("stand_in")
    script = root / "refusing_stand_in.py"
    script.write_text(STAND_IN)
    fmu = build.build_fmu(script, root / "out", check=False)
    assert build.has_guard(fmu)
    md = read_model_description(str(fmu))
    unzipped = extract(str(fmu), str(root / "unzip"))
    made = []

    def make(name):
        messages = []
        fmi.add_log_sink(name, lambda status, text: messages.append(text))
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        slave.instantiate(callbacks=fmi.shared_callbacks(), loggingOn=True)
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.messages = messages
        made.append((name, slave))
        return slave

    yield make, md
    for name, slave in made:
        slave.terminate()
        slave.freeInstance()
        fmi.remove_log_sink(name)


def _raw_deserialize(slave, data: bytes):
    state = fmi2FMUstate(0x5EED)
    buf = (ctypes.c_char * len(data)).from_buffer_copy(data)
    status = slave.dll.fmi2DeSerializeFMUstate(slave.component, buf, len(data), byref(state))
    return status, state.value


def _inner(data: bytes, inner: bytes) -> bytes:
    return _with(data[:HEADER] + inner, size=len(inner))


def test_a_state_the_python_side_refuses_is_refused_with_its_reason(stand_in):
    make, md = stand_in
    slave = make("refusing")
    x = next(v.valueReference for v in md.modelVariables if v.name == "x")
    slave.doStep(0.0, 5.0)
    state = slave.getFMUstate()
    data = bytes(slave.serializeFMUstate(state))
    slave.freeFMUstate(state)
    assert data[HEADER:] == b'{"x": 5.0}'
    slave.doStep(5.0, 5.0)

    status, kept = _raw_deserialize(slave, _inner(data, b"REFUSE:checksum mismatch"))
    assert (status, kept) == (ERROR, 0x5EED)
    assert slave.messages[-1] == "fmi2DeSerializeFMUstate: the state was refused: checksum mismatch"

    # control characters are blanked; a long reason is cut on a UTF-8 boundary
    long = "r\u00e9asons\n" + "\u00e9" * 600  # 9 bytes, then 2 a character: cut in one
    status, kept = _raw_deserialize(slave, _inner(data, b"REFUSE:" + long.encode()))
    assert (status, kept) == (ERROR, 0x5EED)
    text = slave.messages[-1]
    reason = text[len("fmi2DeSerializeFMUstate: the state was refused: "):]
    assert reason.startswith("r\u00e9asons \u00e9\u00e9") and reason.endswith("\u00e9...")
    assert "\ufffd" not in reason and len(reason.encode()) <= 400 + 3

    # an accepted state still round-trips, and the refusals changed nothing
    assert slave.getReal([x]) == [10.0]
    state = slave.deSerializeFMUstate(data)
    slave.setFMUstate(state)
    slave.freeFMUstate(state)
    assert slave.getReal([x]) == [5.0]
    slave.doStep(5.0, 1.0)
    assert slave.getReal([x]) == [6.0]


def test_bytes_that_merely_resemble_the_prefix_are_accepted(stand_in):
    """Only a state that *serialises* to TSREFUSED... is refused, not inner bytes with
    another start (nor an inner state whose bytes are shorter than the prefix)."""
    make, md = stand_in
    slave = make("resembling")
    slave.doStep(0.0, 2.0)
    state = slave.getFMUstate()
    data = bytes(slave.serializeFMUstate(state))
    slave.freeFMUstate(state)
    for inner in (b'{"x": 1.5}', b"1"):
        status, kept = _raw_deserialize(slave, _inner(data, inner))
        assert status == OK and kept not in (0, 0x5EED), inner
        assert slave.dll.fmi2FreeFMUstate(slave.component, byref(fmi2FMUstate(kept))) == OK


def test_bytes_the_glue_refuses_are_refused_by_the_guard_with_its_reason(estimator):
    """End to end with the real Python side, once it speaks the protocol."""
    from turbineshell.fmu import glue

    if getattr(glue, "REFUSED_PREFIX", None) != REFUSED_PREFIX:
        pytest.skip("the glue does not answer refused state bytes with TSREFUSED yet")
    data = _serialised(estimator)
    for inner in (b"garbage", data[HEADER:-5], b""):
        status, state = _deserialize_raw(estimator, _inner(data, inner))
        assert (status, state) == (ERROR, 0x5EED), inner[:20]
        assert estimator.messages[-1].startswith(
            "[Error] fmi2DeSerializeFMUstate: the state was refused: "), estimator.messages[-1]
    estimator.set_values(_estimator_inputs(1))
    estimator.do_step(H, H)  # nothing changed


@pytest.mark.parametrize("name", ["plant", "controller", "deflection"])
def test_crafted_pickle_states_are_refused_through_fmpy_and_run_nothing(fmus, name,
                                                                      tmp_path):
    """The payloads that ran a shell command in each FMU through the old pickle states
    (tests/state_attacks.py, live with an ordinary unpickler: tested there), behind a
    well-formed guard header with this FMU's GUID hash, alone and after a well-formed
    Python-side header: fmi2Error with the reason, nothing runs, the instance goes on."""
    from state_attacks import attacks

    inst = _started(fmus[name], f"attack-{name}")
    try:
        data = _serialised(inst)
        python_header = data[HEADER:HEADER + 16 + struct.unpack_from("<I", data, HEADER + 12)[0]]
        for label, payload in attacks(tmp_path).items():
            for inner in (payload, python_header + payload):
                status, state = _deserialize_raw(inst, _inner(data, inner))
                assert (status, state) == (ERROR, 0x5EED), label
                assert "the state was refused: " in inst.messages[-1], inst.messages[-1]
            assert not (tmp_path / "ran").exists(), f"{label}: the payload ran"
        restored = inst.fmu.deSerializeFMUstate(data)  # the legitimate one still loads
        inst.fmu.setFMUstate(restored)
        inst.fmu.freeFMUstate(restored)
        inst.do_step(0.0, H)
    finally:
        inst.close()


# ---------------------------------------------------------------------- step bound
def test_a_step_longer_than_max_step_s_is_refused_and_changes_nothing(estimator):
    c, step = estimator.fmu.component, estimator.raw("fmi2DoStep")
    estimator.set_values(_estimator_inputs(1))
    assert step(c, H, 1.5 * MAX_STEP_S, 1) == ERROR
    assert ("fmi2DoStep: communicationStepSize = 1500000 s is longer than this FMU's limit "
            "of 1000000 s (max_step_s in resources/guard.txt); call refused, the instance is "
            "unchanged") in estimator.messages[-1]
    assert step(c, H, math.nextafter(MAX_STEP_S, math.inf), 1) == ERROR
    assert step(c, H, MAX_STEP_S, 1) == OK  # the limit itself is allowed
    assert step(c, H + MAX_STEP_S, H, 1) == OK  # and the time went on from there


def test_the_step_limit_is_read_from_guard_txt(fmus, tmp_path):
    short = _fmu_with_guard_txt(fmus["deflection"], tmp_path / "short.fmu", max_step_s="120")
    inst = _started(short, "short-steps")
    try:
        c, step = inst.fmu.component, inst.raw("fmi2DoStep")
        inst.set_values(_estimator_inputs(0))
        assert step(c, 0.0, 180.0, 1) == ERROR
        assert "communicationStepSize = 180 s is longer than this FMU's limit of 120 s" in \
            inst.messages[-1]
        assert step(c, 0.0, 120.0, 1) == OK
        assert step(c, 120.0, 60.0, 1) == OK
    finally:
        inst.close()


# ---------------------------------------------------------------------- the build
def test_the_guard_compiles_warning_free_with_the_build_flags(tmp_path):
    assert build.compile_guard(tmp_path / "guard.so") == tmp_path / "guard.so"
