"""FMU states are data (issue 21): the slaves' serialised states, in process.

A serialised FMU state is a file an importing tool stores and reloads, so its bytes
are untrusted. These tests run the three slave classes in this process (the FMU-level
tests through fmpy and the FMI guard are in ``tests/test_guard_hardening.py``):

- the attacks that ran shell commands through the old pickle states (dotted global
  names, numpy's file writer and reader, a reachable ``pickle.loads``) are refused and
  run nothing, whether sent as they are or inside the state format;
- every forged field of the format (version, header, names, dtypes, shapes, values,
  flags) is refused with a reason naming it, and the instance is left unchanged;
- a legitimate state round-trips bit for bit, also into a new instance, mid-run, with
  faults latched and parameters retuned;
- the declared state attributes are complete: every other attribute of the core's
  controller and observer follows from the parameters.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import pickle
import struct
from pathlib import Path

import numpy as np
import pytest
from state_attacks import attacks as _attacks

from turbineshell.core.controller import CascadedController
from turbineshell.fmu.glue import REFUSED_PREFIX, STATE_MAGIC, STATE_VERSION, FmuState

REPO = Path(__file__).resolve().parents[1]


def _slave_class(folder: str, script: str, name: str):
    """The slave class of ``fmus/<folder>/<script>.py``, loaded as the FMU loads it."""
    spec = importlib.util.spec_from_file_location(script, REPO / "fmus" / folder /
                                                  f"{script}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, name)


TurbineShellPlant = _slave_class("plant", "turbine_shell_plant", "TurbineShellPlant")
CascadedShellController = _slave_class("controller", "cascaded_shell_controller",
                                       "CascadedShellController")
ShellDeflectionEstimator = _slave_class("deflection", "shell_deflection_estimator",
                                        "ShellDeflectionEstimator")

H = 60.0
SLAVES = {"plant": TurbineShellPlant, "controller": CascadedShellController,
          "deflection": ShellDeflectionEstimator}


# ---------------------------------------------------------------------- drivers
def _new(cls):
    return cls(instance_name="test", resources="", visible=False)


def _started(cls):
    slave = _new(cls)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def _vr(slave, name: str) -> int:
    return next(vr for vr, meta in enumerate(slave._meta) if meta[0] == name)


def _drive(slave, k: int) -> None:
    """Varied inputs at step ``k``; from step 8 a what-if change (a failed heater, a
    retuned controller) that the state must carry."""
    v = slave.values
    if isinstance(slave, TurbineShellPlant):
        v[slave.vr_cmd] = [(k // (2 + z % 3) + z) % 3 == 0 for z in range(20)]
        if k == 8:
            slave.set_boolean([_vr(slave, "heater_failed_7")], [True])
    elif isinstance(slave, CascadedShellController):
        v[slave.vr_t_zone] = 520.0 + 25.0 * np.sin(k / 7.0 + np.arange(20))
        v[slave.vr_y_est] = 8e-5 * np.sin(k / 5.0 + np.arange(10))
        v[slave.vr_t_blanket] = 700.0
        on = v[slave.vr_cmd] != 0
        on[6] = on[6] and k < 6  # heater 7 fails at step 6: latched two samples later
        v[slave.vr_power] = np.where(on, v[slave.vr_heater_power], 0.0)
        if k == 8:
            slave.set_real([_vr(slave, "hysteresis_K"), _vr(slave, "K_5_5")], [3.0, 500.0])
    else:
        v[slave.vr_upper] = 600.0 + 10.0 * np.sin(k / 3.0 + np.arange(12))
        v[slave.vr_lower] = 590.0 + 12.0 * np.cos(k / 4.0 + np.arange(12))


def _run(slave, ks) -> np.ndarray:
    rows = []
    for k in ks:
        _drive(slave, k)
        assert slave.do_step(k * H, H) is not False, slave._pending
        rows.append(slave.values.copy())
    return np.array(rows)


def _legit(name: str, steps: int = 10) -> tuple[object, bytes]:
    slave = _started(SLAVES[name])
    _run(slave, range(steps))
    return slave, SLAVES[name]._fmu_state_to_bytes(slave._get_fmu_state())


def _refusal(cls, data: bytes) -> str:
    """The reason ``cls`` gives for refusing ``data`` (fails if it takes the bytes)."""
    state = cls._fmu_state_from_bytes(data)
    serialised = cls._fmu_state_to_bytes(state)
    assert serialised.startswith(REFUSED_PREFIX), "the forged state was taken"
    return serialised[len(REFUSED_PREFIX):].decode()


# ---------------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", SLAVES)
def test_a_state_round_trips_bit_for_bit_into_a_new_instance(name):
    """Saved after 12 steps (after the what-if change of step 8), serialised, loaded into
    a new, never initialised instance: the next 12 steps equal the uninterrupted run."""
    cls = SLAVES[name]
    reference = _started(cls)
    expected = _run(reference, range(24))

    slave = _started(cls)
    _run(slave, range(12))
    data = cls._fmu_state_to_bytes(slave._get_fmu_state())
    assert data.startswith(STATE_MAGIC)
    fresh = _new(cls)
    state = cls._fmu_state_from_bytes(data)
    assert isinstance(state, FmuState), cls._fmu_state_to_bytes(state)
    fresh._set_fmu_state(state)
    assert fresh._pending == []
    np.testing.assert_array_equal(_run(fresh, range(12, 24)), expected[12:])


@pytest.mark.parametrize("name", SLAVES)
def test_a_state_taken_before_initialisation_restores_the_phase(name):
    cls = SLAVES[name]
    early = _new(cls)
    state = early._get_fmu_state()
    running = _started(cls)
    _run(running, range(3))
    running._set_fmu_state(cls._fmu_state_from_bytes(cls._fmu_state_to_bytes(state)))
    assert running._pending == [] and running._initialized is False
    running.setup_experiment(0.0)
    running.enter_initialization_mode()
    running.exit_initialization_mode()
    np.testing.assert_array_equal(_run(running, range(4)), _run(_started(cls), range(4)))


def test_the_declared_controller_state_is_complete():
    """Every attribute of the core's controller and observer that is not a declared
    state field equals that of a controller built anew from the same parameters: a
    new dynamic attribute not added to STATE_FIELDS fails here."""
    slave = _started(CascadedShellController)
    _run(slave, range(15))
    ctrl, anew = slave.ctrl, CascadedController(slave.ctrl.cp)
    for obj, new, fields in ((ctrl, anew, CascadedController.STATE_FIELDS),
                             (ctrl.check, anew.check, type(ctrl.check).STATE_FIELDS)):
        for key, value in vars(obj).items():
            if key in fields or key in ("check", "cp", "design"):
                continue
            other = vars(new).get(key, getattr(new, key))
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, other, err_msg=key)
            else:
                assert value == other, key
        assert any(not np.array_equal(np.asarray(getattr(obj, f)), np.asarray(getattr(new, f)),
                                      equal_nan=True) for f in fields), "nothing ran"


# ---------------------------------------------------------------------- pickle attacks
def test_the_attack_payloads_are_live_with_an_ordinary_unpickler(tmp_path):
    """The oracle for the refusals below: these bytes do run a command when unpickled."""
    attacks = _attacks(tmp_path)
    pickle.loads(attacks["dotted name"])
    assert (tmp_path / "ran").exists()
    (tmp_path / "ran").unlink()
    pickle.loads(attacks["numpy reader"])
    assert (tmp_path / "ran").exists()


@pytest.mark.parametrize("name", SLAVES)
def test_pickle_attacks_are_refused_and_run_nothing(name, tmp_path):
    cls = SLAVES[name]
    slave, legit = _legit(name, 3)
    before = copy.deepcopy(slave.values)
    header_len = struct.unpack_from("<10sHI", legit)[2]
    for label, payload in _attacks(tmp_path).items():
        # as they are, and as the data of a well-formed header that claims them
        forged_header = json.dumps({"model": cls.__name__, "base": {}, "scalars": {},
                                    "arrays": [["values", "|O", [1]]]}).encode()
        inside = (struct.pack("<10sHI", STATE_MAGIC, STATE_VERSION, len(forged_header))
                  + forged_header + payload)
        appended = legit[:struct.calcsize("<10sHI") + header_len] + payload
        for data in (payload, inside, appended):
            assert _refusal(cls, data), label
            state = cls._fmu_state_from_bytes(data)
            slave._set_fmu_state(state)
            assert slave._pending.pop().startswith("fmi2SetFMUstate: not a state of this FMU")
            np.testing.assert_array_equal(slave.values, before)
        assert not (tmp_path / "ran").exists(), f"{label}: the payload ran"


# ---------------------------------------------------------------------- forged fields
def _forge(data: bytes, edit) -> bytes:
    """Re-serialise ``data`` after ``edit(state)`` changed its parsed fields."""
    state = FmuState.from_bytes(data)
    edit(state)
    return state.to_bytes()


def _set_array(name, value):
    def edit(state):
        state.arrays[name] = value
    return edit


def _header_edit(edit):
    """Rewrite the JSON header of serialised bytes (for forgeries to_bytes cannot make)."""
    def apply(data: bytes) -> bytes:
        fmt = "<10sHI"
        magic, version, n = struct.unpack_from(fmt, data)
        start = struct.calcsize(fmt)
        header = json.loads(data[start:start + n])
        header = edit(header)
        raw = json.dumps(header).encode()
        return struct.pack(fmt, magic, version, len(raw)) + raw + data[start + n:]
    return apply


def _controller_forgeries(slave) -> dict:
    vr_mode, vr_t = _vr(slave, "mode"), _vr(slave, "T_zone_3")
    values = slave.values.copy()
    out_of_range, nan_input = values.copy(), values.copy()
    out_of_range[vr_mode] = 7
    nan_input[vr_t] = np.nan
    return {
        "outside its range": lambda d: _forge(d, _set_array("values", out_of_range)),
        "T_zone_3": lambda d: _forge(d, _set_array("values", nan_input)),
        "expected |b1 (20, 1)": lambda d: _forge(
            d, _set_array("ctrl.heater_on", np.zeros((21, 1), bool))),
        "ctrl.references holds a value that is not finite": lambda d: _forge(
            d, _set_array("ctrl.references", np.full((20, 1), np.nan))),
        "unknown ['ctrl.cp']": lambda d: _forge(d, _set_array("ctrl.cp", np.zeros(3))),
        "missing ['ctrl.isolate']": lambda d: _forge(
            d, lambda s: s.arrays.pop("ctrl.isolate")),
        "_next_sample is a float, expected int": lambda d: _forge(
            d, lambda s: s.scalars.__setitem__("_next_sample", 1.5)),
        "this is a 'CascadedShellController'": lambda d: _forge(
            d, lambda s: setattr(s, "model", "TurbineShellPlant")),
        "invalid value reference 'x'": lambda d: _forge(
            d, lambda s: s.base.__setitem__("invalid", {"x": "m"})),
        "built and initialized must be bools": lambda d: _forge(
            d, lambda s: s.base.__setitem__("initialized", 1)),
        "version 1": lambda d: d[:10] + struct.pack("<H", 1) + d[12:],
        "do not start with this package's state format": lambda d: b"\x80\x04" + d[2:],
        "runs past the end": lambda d: d[:-8],
        "bytes after the last array": lambda d: d + b"\0" * 8,
        "the header is not JSON": lambda d: d[:16] + b"}" + d[17:],
        "allowed: <f8": _header_edit(lambda h: h | {"arrays": [["values", "|O", [553]]]}),
        "at most 3 dimensions": _header_edit(lambda h: h | {"arrays": [["values", "<f8",
                                                                          [10**8]]]}),
        "exactly the keys": _header_edit(lambda h: h | {"code": "__import__('os')"}),
        "not a new dotted attribute path": _header_edit(
            lambda h: h | {"arrays": [["__class__.__init__", "<f8", [1]]]}),
    }


def test_every_forged_field_is_refused_with_its_reason():
    slave, data = _legit("controller", 12)
    before = slave.values.copy()
    for expected, forge in _controller_forgeries(slave).items():
        reason = _refusal(CascadedShellController, forge(data))
        assert expected in reason, (expected, reason)
        slave._set_fmu_state(CascadedShellController._fmu_state_from_bytes(forge(data)))
        assert expected in slave._pending.pop()
    np.testing.assert_array_equal(slave.values, before)
    _run(slave, range(12, 14))  # untouched, it goes on


def test_a_forged_state_cannot_make_the_controller_work_without_bound():
    """A restored observer clock far in the past would make the next step predict for
    ever: the step is refused (fmi2Discard) with the bound in the message."""
    slave, data = _legit("controller", 3)
    forged = _forge(data, lambda s: s.scalars.__setitem__("ctrl.check._last_time_s", -1e12))
    slave._set_fmu_state(CascadedShellController._fmu_state_from_bytes(forged))
    assert slave._pending == []
    assert slave.do_step(3 * H, H) is False
    assert "more than 20000 sample periods" in slave.log_queue[-1].msg
