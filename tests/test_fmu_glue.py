"""Tests of turbineshell.fmu (GuardedSlave + build tool) on the toy slave in tests/fmu_toy."""

import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402  (fmpy.fmi2 does not export it)
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from orchestration.cosim import fmi  # noqa: E402
from turbineshell.fmu import build  # noqa: E402

#: Every test here builds a toy FMU with pythonfmu (or tries to) and loads it.
pytestmark = pytest.mark.slow

SCRIPT = ROOT / "tests" / "fmu_toy" / "toy_slave.py"
PACKAGE = ROOT / "src" / "turbineshell"
OK, DISCARD, FATAL = 0, 2, 4


@pytest.fixture(scope="session")
def toy_package(tmp_path_factory):
    """The package as the real FMUs carry it (orchestration.interop.fmus.BUNDLE)."""
    from orchestration.interop.fmus import stage_bundle

    return stage_bundle(tmp_path_factory.mktemp("bundle"))


@pytest.fixture(scope="session")
def toy_fmu(tmp_path_factory, toy_package):
    out = tmp_path_factory.mktemp("fmu")
    return build.build_fmu(SCRIPT, out, [toy_package])  # validates; raises on problems


@pytest.fixture(scope="session")
def toy_md(toy_fmu):
    return read_model_description(str(toy_fmu))


@pytest.fixture(scope="session")
def unzipdir(toy_fmu, tmp_path_factory):
    return extract(str(toy_fmu), str(tmp_path_factory.mktemp("unzip")))


class Toy:
    """One FMU2Slave instance of the toy with a log-capturing callback."""

    def __init__(self, md, unzipdir, logging_on=True, name="toy"):
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages = []

        # fmpy's logger proxy has one process-wide target: share the project's
        # never-freed callbacks and route this instance's messages by name.
        base, k = name, 1
        while name in fmi._SINKS:
            k += 1
            name = f"{base}{k}"
        fmi.add_log_sink(name, lambda status, text: self.messages.append((status, text)))
        cb = fmi.shared_callbacks()
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
        self.fmu.setupExperiment(startTime=0.0, stopTime=100.0)
        self.fmu.enterInitializationMode()
        self.t = 0.0

    def init(self):
        self.fmu.exitInitializationMode()
        return self

    def set(self, **values):
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, h=1.0):
        self.fmu.doStep(self.t, h)
        self.t += h

    def step_status(self, h=1.0):
        try:
            self.step(h)
            return OK
        except FMICallException as e:
            return e.status

    def log_text(self):
        return "\n".join(m for _, m in self.messages)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture
def toy(toy_md, unzipdir):
    instances = []

    def make(**kw):
        instances.append(Toy(toy_md, unzipdir, **kw))
        return instances[-1]

    yield make
    for inst in instances:
        inst.close()


# ---------------------------------------------------------------------- build + XML
def test_fmpy_and_fmutool_report_no_problems(toy_fmu):
    assert validate_fmu(str(toy_fmu)) == []
    assert build.validate(toy_fmu) == []
    proc = subprocess.run(build._fmutool_command() + ["-input", str(toy_fmu), "-check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout
    assert "No semantic error" in proc.stdout


def test_validate_detects_problems(tmp_path, toy_fmu):
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(toy_fmu) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":  # drop the start value of input q_1
                data = data.replace(b'<Real start="0" unit="W" />', b'<Real unit="W" />', 1)
                data = data.replace(b"<InitialUnknowns>", b"<InitialUnknowns_>", 1)
                data = data.replace(b"</InitialUnknowns>", b"</InitialUnknowns_>", 1)
            zout.writestr(info, data)
    problems = build.validate(bad)
    assert any(p.startswith("fmpy:") for p in problems)
    assert any(p.startswith("fmutool:") and "q_1" in p for p in problems), problems


def test_units_default_experiment_and_structure(toy_md):
    units = {u.name: u for u in toy_md.unitDefinitions}
    assert {"K", "m", "W", "J", "s", "W/K", "J/K"} <= set(units)
    degc = units["K"].displayUnits[0]
    assert (degc.name, degc.factor, degc.offset) == ("degC", 1.0, -273.15)
    mm = units["m"].displayUnits[0]
    assert (mm.name, mm.factor) == ("mm", 1000.0)
    v = {x.name: x for x in toy_md.modelVariables}
    assert (v["T_7"].unit, v["T_7"].displayUnit) == ("K", "degC")
    assert (v["deflection"].unit, v["deflection"].displayUnit) == ("m", "mm")
    assert v["q_1"].unit == "W" and v["C"].unit == "J/K" and v["G"].unit == "W/K"
    assert v["contact_resistance_factor_7"].unit is None  # [-] is dimensionless
    assert v["gain"].unit is None  # [1]
    exp = toy_md.defaultExperiment
    assert tuple(map(float, (exp.startTime, exp.stopTime, exp.stepSize))) == (0.0, 100.0, 1.0)
    outputs = {x for x in toy_md.modelVariables if x.causality == "output"}
    assert {u.variable for u in toy_md.outputs} == outputs
    assert {u.variable for u in toy_md.initialUnknowns} == outputs
    assert len(outputs) == 23


def test_postprocess_is_idempotent_and_keeps_other_members(toy_fmu, tmp_path):
    with zipfile.ZipFile(toy_fmu) as z:
        xml = z.read("modelDescription.xml")
        names = z.namelist()
        so = z.read("binaries/linux64/ToySlave.so")
    assert build.postprocess_model_description(xml) == xml
    copy = tmp_path / "again.fmu"
    shutil.copy(toy_fmu, copy)
    build.postprocess_fmu(copy)
    with zipfile.ZipFile(copy) as z:
        assert z.namelist() == names
        assert z.read("modelDescription.xml") == xml
        assert z.read("binaries/linux64/ToySlave.so") == so
        assert "resources/turbineshell/fmu/glue.py" in names


def test_is_stale(toy_fmu, toy_package, tmp_path):
    assert not build.is_stale(toy_fmu, build.fmu_sources(SCRIPT, [toy_package]))
    changed = tmp_path / SCRIPT.name
    changed.write_text(SCRIPT.read_text() + "\n# changed\n")
    assert build.is_stale(toy_fmu, build.fmu_sources(changed, [toy_package]))
    assert build.is_stale(toy_fmu, build.fmu_sources(SCRIPT, [toy_package], guard=False))
    assert build.is_stale(tmp_path / "missing.fmu", build.fmu_sources(SCRIPT, [toy_package]))
    # build_fmu(if_stale=True) reuses the current FMU instead of rebuilding it
    mtime = toy_fmu.stat().st_mtime_ns
    assert build.build_fmu(SCRIPT, toy_fmu.parent, [toy_package], if_stale=True) == toy_fmu
    assert toy_fmu.stat().st_mtime_ns == mtime


def test_build_failure_is_loud(tmp_path):
    broken = tmp_path / "broken_slave.py"
    broken.write_text("raise ImportError('no such thing')\n")
    with pytest.raises(build.BuildError, match="no such thing"):
        build.build_fmu(broken, tmp_path / "out", [PACKAGE])
    rc = build.main(["build", str(broken), "-o", str(tmp_path / "out")])
    assert rc == 1


def test_validation_failure_is_loud(tmp_path):
    bad = tmp_path / "invalid_slave.py"  # an Integer output without variability is "continuous"
    bad.write_text(
        "from pythonfmu import Fmi2Causality, Fmi2Slave, Integer\n"
        "class InvalidSlave(Fmi2Slave):\n"
        "    def __init__(self, **kw):\n"
        "        super().__init__(**kw)\n"
        "        self.k = 0\n"
        "        self.register_variable(Integer('k', causality=Fmi2Causality.output))\n"
        "    def do_step(self, t, h):\n"
        "        return True\n"
    )
    with pytest.raises(build.BuildError, match="failed validation") as exc:
        build.build_fmu(bad, tmp_path / "out")
    assert "fmpy:" in str(exc.value) and "fmutool:" in str(exc.value)
    assert build.is_stale(tmp_path / "out" / "InvalidSlave.fmu", [bad])  # no stamp left
    assert build.main(["validate", str(tmp_path / "out" / "InvalidSlave.fmu")]) == 1


# ---------------------------------------------------------------------- runtime
def test_runs_under_fmpy(toy):
    s = toy().init()
    assert s.get("T_1", "T_20") == [300.0, 300.0]
    s.set(**{f"q_{i}": 100.0 for i in range(1, 21)})
    for _ in range(10):
        s.step()
    T = s.get(*[f"T_{i}" for i in range(1, 21)])
    assert all(300.0 < t < 301.0 for t in T)
    assert T == pytest.approx([T[0]] * 20)  # identical zones (factor 1)
    assert s.fmu.getInteger([s.vr["step_count"]]) == [10]
    assert s.fmu.getBoolean([s.vr["saturated"]]) == [0]
    assert s.get("deflection")[0] > 0.0


def test_contact_resistance_parameter_is_used(toy):
    s = toy()
    s.set(contact_resistance_factor_7=10.0)
    s.init()
    s.set(q_1=100.0, q_7=100.0)
    for _ in range(50):
        s.step()
    t1, t7 = s.get("T_1", "T_7")
    assert t7 > t1 > 300.0  # less loss conductance in zone 7


def test_nan_input_gives_discard_then_recovers(toy):
    s = toy().init()
    s.set(q_3=math.nan)  # setReal itself can only return OK
    assert "input 'q_3' = nan is invalid: allowed range [0, 100000]" in s.log_text()
    for _ in range(2):  # sticky until a valid value is set
        with pytest.raises(FMICallException) as exc:
            s.step()
        assert exc.value.status == DISCARD
    assert s.messages[-1][0] == 3  # logged with fmi2Error status
    assert "doStep(t=0) refused" in s.messages[-1][1] and "q_3" in s.messages[-1][1]
    s.set(q_3=50.0)
    s.step()
    assert s.get("T_3")[0] > 300.0


def test_out_of_range_input(toy):
    s = toy().init()
    s.set(T_amb=1000.0)
    assert "input 'T_amb' = 1000 is invalid: allowed range [200, 400]" in s.log_text()
    assert s.step_status() == DISCARD
    s.set(T_amb=350.0)
    assert s.step_status() == OK


def test_nan_parameter_blocks_initialization(toy):
    s = toy()
    s.set(contact_resistance_factor_7=math.nan)
    msg = "parameter 'contact_resistance_factor_7' = nan is invalid: allowed range [0.01, 100]"
    assert msg in s.log_text()
    s.init()  # exitInitializationMode can only return OK (or Fatal)
    for _ in range(2):
        with pytest.raises(FMICallException) as exc:
            s.step()
        assert exc.value.status not in (OK, FATAL)
    assert "initialization refused" in s.messages[-1][1] and msg in s.messages[-1][1]


def test_out_of_range_parameter_and_integer(toy):
    s = toy()
    s.set(C=0.0)
    s.fmu.setInteger([s.vr["n_substeps"]], [0])
    text = s.log_text()
    assert "parameter 'C' = 0 is invalid: allowed range [1, 1000000000]" in text
    assert "parameter 'n_substeps' = 0 is invalid: allowed range [1, 100]" in text
    s.init()
    assert s.step_status() == DISCARD


def test_fixed_parameter_after_init_and_output_are_rejected_once(toy):
    s = toy().init()
    s.set(C=5e3)
    assert "fixed parameter 'C' cannot be set after initialization" in s.log_text()
    assert s.step_status() == DISCARD
    assert s.step_status() == OK
    s.set(T_5=1.0)
    assert "output 'T_5' cannot be set" in s.log_text()
    assert s.step_status() == DISCARD
    assert s.step_status() == OK
    assert s.get("T_5")[0] == pytest.approx(300.0)


def test_tunable_parameter_after_init(toy):
    s = toy().init()
    s.set(gain=2.0)
    assert s.step_status() == OK
    s.set(gain=-1.0)
    assert "parameter 'gain' = -1 is invalid: allowed range [0, 10]" in s.log_text()
    assert s.step_status() == DISCARD
    s.set(gain=0.5)
    assert s.step_status() == OK


def test_exception_in_step_is_logged_and_discarded(toy):
    s = toy().init()
    s.fmu.setInteger([s.vr["fault_mode"]], [1])
    with pytest.raises(FMICallException) as exc:
        s.step()
    assert exc.value.status == DISCARD
    assert "Traceback" in s.log_text() and "RuntimeError: injected fault in step()" in s.log_text()
    s.fmu.setInteger([s.vr["fault_mode"]], [0])
    assert s.step_status() == OK
    s.fmu.setInteger([s.vr["fault_mode"]], [2])  # NaN outputs
    assert s.step_status() == DISCARD
    assert "non-finite outputs: 'T_1'" in s.log_text()


def test_bad_value_references(toy):
    s = toy().init()
    assert math.isnan(s.fmu.getReal([s.vr["n_substeps"]])[0])  # Integer vr asked as Real
    assert "is not a Real variable" in s.log_text()
    assert s.step_status() == DISCARD
    s.fmu.setReal([9999], [1.0])
    assert "valueReference 9999 does not exist" in s.log_text()
    assert s.step_status() == DISCARD
    last = s.get("deflection")[0]
    s.fmu.setReal([2**32 - 1], [123.0])  # arrives in Python as -1: must not alias the last vr
    assert "valueReference -1 does not exist" in s.log_text()
    assert s.step_status() == DISCARD
    assert s.get("deflection")[0] == last
    assert s.step_status() == OK


def test_statuses_without_logging(toy):
    s = toy(logging_on=False).init()
    s.set(q_1=math.inf)
    assert s.step_status() == DISCARD
    assert s.messages == []


def test_reset_clears_errors(toy):
    s = toy()
    s.set(T0=math.nan)
    s.init()
    assert s.step_status() == DISCARD
    s.fmu.reset()
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    s.t = 0.0
    assert s.step_status() == OK

