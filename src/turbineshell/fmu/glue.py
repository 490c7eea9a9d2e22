"""Guarded base class for pythonfmu 0.7.0 (FMI 2.0 co-simulation) slaves.

How pythonfmu 0.7.0 maps Python behaviour to FMI statuses
---------------------------------------------------------
Read from the C++ wrapper (NTNU-IHB/PythonFMU ``pythonfmu-export/src/pythonfmu/
PySlaveInstance.cpp`` + ``fmi2.cpp``) and confirmed under fmpy 0.3.32 ``FMU2Slave``:

* ``do_step`` returning a falsy value (False, None) -> **fmi2Discard**; True -> fmi2OK.
  This is the *only* non-OK, non-Fatal status Python can produce.
* Return values of ``setup_experiment``, ``enter_initialization_mode``,
  ``exit_initialization_mode``, ``terminate`` and all ``set_*`` are ignored -> fmi2OK.
* Any exception escaping *any* Python method (do_step, setup/enter/exit init, set_real,
  set_integer, set_boolean, a property setter; get_* per the source) -> **fmi2Fatal**:
  ``"Fatal py exception encountered: [doStep] ...\\nRuntimeError('...')"``.  The wrapper then
  drops its references to the Python instance; later calls are use-after-free: after a
  raising ``do_step`` the next ``fmi2Terminate`` segfaulted the host (observed).
  If a log message was queued before the exception, the exception text is lost
  ("unknown error").  There is no safe path to fmi2Error (only C++ exceptions map to it).
* ``log(msg, status)`` only queues a message; the queue is flushed to the host's
  ``fmi2CallbackLogger`` after each successful call, with the given status and category
  (default ``logStatus<Status>`` / ``logAll``).  The logged status never changes the
  returned status.  Messages reach the host only if ``loggingOn=True`` (instantiate or
  ``fmi2SetDebugLogging``); the Fatal message itself is subject to the same switch.
* ``setup_experiment`` is called as ``setup_experiment(start, stop, tolerance)`` (an
  undefined tolerance arrives as None).  ``fmi2Reset`` re-runs the class constructor.
  Value references are passed as C ``int``: a vr >= 2**31 arrives negative.

What the FMI guard adds in front
--------------------------------
The built FMUs' Linux binary is the FMI guard (``guard/fmi2_guard.c``, see
:func:`turbineshell.fmu.build.install_guard`), with pythonfmu's binary behind it. The
guard answers calls out of the FMI 2.0 co-simulation state machine, a step size that is
not finite and > 0 or above ``MAX_STEP_S`` and a ``currentCommunicationPoint`` other than
the end of the previous step with **fmi2Error** and a logged message, before any Python
runs; it refuses (``NULL``, with the reason) a GUID other than the model description's
and a resource location that is not a usable local folder; it wraps FMU states with its
phase and time (checked when a state is read back), and ignores a second
``fmi2FreeInstance``. What remains for this class is what only the model knows: the
values.

FMU states and signals
----------------------
``fmi2GetFMUstate`` takes everything of an instance that can change as plain data
(:class:`FmuState`: the values of every variable, the glue's flags and messages, and the
slave's declared ``state_leaves``), so a restored state replays exactly. Serialised, a
state is a versioned format of a JSON header and raw float64/int64/int8/bool arrays
(:meth:`FmuState.to_bytes`); its bytes are untrusted input (an importer stores them in a
file) and are read as data only, never unpickled or evaluated. Deserialisation checks
them whole: the format and version, every name, dtype and shape against a new instance
rebuilt from the state's values with the slave's own :meth:`GuardedSlave.initialize`
(so no object, type or code comes from the bytes), every value inside its variable's
range, finite values where a run keeps them finite. Refused bytes give a state whose
bytes start with ``REFUSED_PREFIX`` and the reason, which the FMI guard turns into
fmi2Error from ``fmi2DeSerializeFMUstate`` with that message. A Python signal handler
never runs inside an FMU call (:func:`defer_signals_in_fmu`): a Ctrl-C reaches the host's
own code as its KeyboardInterrupt, never as an FMI error; every call is bounded
(``MAX_STEP_S``, and the controller's sample periods per step), so it does so promptly.

Where this class reports bad values
-----------------------------------
Every value the host sets is checked (finite, inside ``[lo, hi]``, right type, settable)
inside ``set_real/set_integer/set_boolean``; nothing ever raises out of this class.

* The set call returns fmi2OK (nothing else is possible) but logs, at fmi2Error status,
  e.g. ``parameter 'contact_resistance_factor_7' = nan is invalid: allowed range [0.01, 100]``.
* An invalid value of a settable variable is stored and marked; **every** following
  ``doStep`` returns **fmi2Discard** (logging the reason) until a valid value is set.
* Setting an output, a fixed parameter after initialization, an unknown value reference or a
  variable of another type is rejected (value not stored) and makes the *next* ``doStep``
  return fmi2Discard.  So does a ``get_*`` of an unknown/other-type vr (it returns NaN/0).
* Invalid parameters/inputs at ``exitInitializationMode`` (or an exception in
  :meth:`GuardedSlave.initialize`) make the instance refuse every ``doStep`` (fmi2Discard)
  until ``fmi2Reset`` / re-instantiation.
* An exception in :meth:`GuardedSlave.step` is logged with its traceback -> fmi2Discard for
  that step; non-finite outputs after a step -> fmi2Discard.
"""

from __future__ import annotations

import _signal
import _thread
import copy
import json
import math
import re
import signal
import struct
import threading
import traceback
from abc import abstractmethod
from collections.abc import Sequence

import numpy as np
from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
)
from pythonfmu.enums import Fmi2Status

__all__ = ["GuardedSlave", "parse_unit", "REAL", "INTEGER", "BOOLEAN", "defer_signals_in_fmu"]

REAL, INTEGER, BOOLEAN = 0, 1, 2
_KIND_NAMES = ("Real", "Integer", "Boolean")
_VAR_CLASSES = (Real, Integer, Boolean)
_FMAX = float(np.finfo(float).max)
#: The longest communication step any of the FMUs accepts [s] (about 11.6 days). A
#: longer one is refused (fmi2Error from the FMI guard, which reads this value from
#: ``resources/guard.txt``; fmi2Discard from Python without the guard), so that no
#: single FMU call can run for long and a signal always reaches the host promptly.
MAX_STEP_S = 1.0e6
_UNIT_RE = re.compile(r"\[([^\[\]]+)\]\s*$")
_NO_UNIT = {"-", "1", ""}


def parse_unit(description: str | None) -> str | None:
    """Return the unit in a description's trailing ``[unit]``, or None.

    ``"Zone 7 thermocouple temperature [K]"`` -> ``"K"``; ``[-]`` and ``[1]`` mean
    dimensionless and give None.
    """
    m = _UNIT_RE.search(description or "")
    unit = m.group(1).strip() if m else ""
    return None if unit in _NO_UNIT else unit


def _fmt(x: float) -> str:
    return f"{x:.10g}"


# ---------------------------------------------------------------------- signals
#: Methods through which a host enters an FMU's Python code (pythonfmu's wrapper calls them).
FMI_ENTRY_POINTS = (
    "__init__", "setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
    "do_step", "terminate", "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string", "_get_fmu_state",
    "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes", "_get_log_queue",
)
_ENTRY_CODES: set = set()


def _register_entry_points(cls) -> None:
    for name in FMI_ENTRY_POINTS:
        fn = cls.__dict__.get(name)
        fn = getattr(fn, "__func__", fn)  # staticmethod
        if hasattr(fn, "__code__"):
            _ENTRY_CODES.add(fn.__code__)


def _inside_fmu_call(frame) -> bool:
    while frame is not None:
        if frame.f_code in _ENTRY_CODES:
            return True
        frame = frame.f_back
    return False


class _Deferring:
    """A Python signal handler that never runs inside an FMU call.

    An exception raised by a handler (KeyboardInterrupt from Python's default SIGINT
    handler, or a host's own) inside the FMU's Python code would reach pythonfmu's
    wrapper, which answers fmi2Fatal and leaves the instance unusable. Inside an FMU
    call this handler has the signal raised again 1 ms later, from a helper thread
    (``_thread.interrupt_main``; raising it from the handler itself would call the
    handler again at once, recursively), until it finds the main thread back in the
    host's own code, and calls the host's handler there. The FMU call completes as if
    no signal had come; the host sees its KeyboardInterrupt (or its own handler's
    effect) about a millisecond after the call returned.
    """

    #: How many times a signal was held back in this process (a diagnostic for tests).
    held = 0

    def __init__(self, signum: int, host_handler):
        self.signum, self.host_handler = signum, host_handler

    def __call__(self, signum, frame):
        if _inside_fmu_call(frame):
            _Deferring.held += 1
            retry = threading.Timer(0.001, _thread.interrupt_main, (signum,))
            retry.daemon = True
            retry.start()
            return None
        return self.host_handler(signum, frame)


_getsignal = _signal.getsignal
_SIGINT, _SIGTERM = int(signal.SIGINT), int(signal.SIGTERM)


def defer_signals_in_fmu() -> None:
    """Wrap the host's Python handlers of SIGINT and SIGTERM in :class:`_Deferring`.

    Only a Python callable is wrapped (``SIG_DFL``/``SIG_IGN`` are the OS's business,
    not an exception), only from the main thread (where Python runs handlers), and a
    handler already wrapped is left alone. Called at instantiation and at every doStep,
    so a handler the host installs later is wrapped too.
    """
    # Called at every doStep: the common case (nothing new to wrap) is two lookups,
    # made with _signal's getsignal (signal.getsignal adds an enum conversion, 1.8 us).
    todo = [(s, h) for s, h in ((_SIGINT, _getsignal(_SIGINT)), (_SIGTERM, _getsignal(_SIGTERM)))
            if callable(h) and type(h) is not _Deferring]
    if todo and threading.current_thread() is threading.main_thread():
        for signum, current in todo:
            try:
                signal.signal(signum, _Deferring(signum, current))
            except ValueError:
                # "signal only works in main thread of the main interpreter": a host
                # that embeds Python and calls in from another thread (the C host via
                # pythonfmu's worker thread). Python never runs handlers there, so
                # there is nothing to hold back.
                return


# ---------------------------------------------------------------------- FMU state
#: pythonfmu's own attributes and this class's lookup tables: built by the constructor,
#: the same in every state of an instance, so not part of an FMU state.
_NOT_STATE = frozenset({
    "vars", "instance_name", "resources", "visible", "log_queue", "guid", "author",
    "license", "version", "copyright", "modelName", "description", "default_experiment",
    "_meta", "_get_cache", "_set_cache", "_out_real",
})

#: First bytes of a serialised state (after the FMI guard's header), and its version: a
#: state of another version is refused by name, never guessed at.
STATE_MAGIC = b"TSFMUSTATE"
STATE_VERSION = 2
#: What the Python side answers for bytes it refused, when the FMI guard asks for the
#: state's bytes back (the guard then answers fmi2DeSerializeFMUstate with fmi2Error and
#: this reason). A valid state never starts with it.
REFUSED_PREFIX = b"TSREFUSED\n"
#: Limits on a serialised state: its size, its header, the arrays and names in it.
STATE_MAX_BYTES = 64 * 2**20
_HEADER_MAX_BYTES = 4 * 2**20
_MAX_ARRAYS = 512
_MAX_TEXT = 65536
#: The array types a state may hold (little-endian float64, int64, int8 and bool).
_STATE_DTYPES = {"<f8": np.dtype("<f8"), "<i8": np.dtype("<i8"), "|i1": np.dtype("|i1"),
                 "|b1": np.dtype("|b1")}
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_PREFIX = struct.Struct("<10sHI")  # magic, version, header length


class StateError(ValueError):
    """A serialised or saved FMU state that this instance cannot take, with the reason."""


class FmuState:
    """A saved FMU state: plain data only.

    Attributes
    ----------
    model : str
        Class name of the slave that took it.
    base : dict
        The glue's own state: ``initialized``, ``init_error``, ``invalid`` (value
        reference -> message), ``pending`` messages, ``start_time``, ``stop_time``,
        ``tolerance``; JSON types only.
    arrays : dict of str to numpy.ndarray
        ``values`` (every variable by value reference) and the slave's declared
        state arrays (:attr:`GuardedSlave.state_leaves`), by dotted attribute path.
    scalars : dict of str to bool, int or float
        The declared scalar state attributes, by dotted path.
    """

    __slots__ = ("model", "base", "arrays", "scalars")

    def __init__(self, model: str, base: dict, arrays: dict, scalars: dict):
        self.model, self.base, self.arrays, self.scalars = model, base, arrays, scalars

    def to_bytes(self) -> bytes:
        """The versioned serialised form: magic, version, a JSON header naming every
        array's dtype and shape, then the arrays' raw little-endian bytes."""
        names = list(self.arrays)
        header = json.dumps({
            "model": self.model, "base": self.base, "scalars": self.scalars,
            "arrays": [[n, self.arrays[n].dtype.str, list(self.arrays[n].shape)]
                       for n in names],
        }, allow_nan=True, separators=(",", ":")).encode("utf-8")
        body = b"".join(np.ascontiguousarray(self.arrays[n]).tobytes() for n in names)
        return _PREFIX.pack(STATE_MAGIC, STATE_VERSION, len(header)) + header + body

    @classmethod
    def from_bytes(cls, data: bytes) -> FmuState:
        """Parse serialised bytes as data (JSON and raw arrays, never code); every
        structural fault raises :class:`StateError` naming it."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise StateError(f"expected bytes, got {type(data).__name__}")
        data = bytes(data)
        if len(data) > STATE_MAX_BYTES:
            raise StateError(f"{len(data)} bytes is more than a state can hold "
                             f"({STATE_MAX_BYTES} bytes)")
        if len(data) < _PREFIX.size or data[:len(STATE_MAGIC)] != STATE_MAGIC:
            raise StateError("the bytes do not start with this package's state format "
                             f"({STATE_MAGIC.decode()}): not a state of these FMUs")
        _, version, header_len = _PREFIX.unpack_from(data)
        if version != STATE_VERSION:
            raise StateError(f"state format version {version}, this FMU reads version "
                             f"{STATE_VERSION} only (serialised by another build)")
        if header_len > min(_HEADER_MAX_BYTES, len(data) - _PREFIX.size):
            raise StateError(f"header length {header_len} bytes does not fit the "
                             f"{len(data)} bytes given")
        try:
            header = json.loads(data[_PREFIX.size:_PREFIX.size + header_len].decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as err:
            raise StateError(f"the header is not JSON ({err})") from None
        model, base, scalars, table = _header_fields(header)
        arrays, offset = {}, _PREFIX.size + header_len
        for entry in table:
            name, dtype, shape = _array_entry(entry, arrays)
            size = dtype.itemsize * math.prod(shape)
            if offset + size > len(data):
                raise StateError(f"array {name!r} ({dtype.str}, shape {tuple(shape)}) runs "
                                 "past the end of the bytes")
            arrays[name] = np.frombuffer(data, dtype, math.prod(shape), offset).reshape(
                shape).copy()
            offset += size
        if offset != len(data):
            raise StateError(f"{len(data) - offset} bytes after the last array")
        return cls(model, base, arrays, scalars)


def _header_fields(header) -> tuple:
    keys = {"model", "base", "scalars", "arrays"}
    if not isinstance(header, dict) or set(header) != keys:
        got = sorted(header) if isinstance(header, dict) else type(header).__name__
        raise StateError(f"the header must have exactly the keys {sorted(keys)}, got {got}")
    model, base, scalars, table = (header[k] for k in ("model", "base", "scalars", "arrays"))
    if not isinstance(model, str) or len(model) > 200:
        raise StateError("the header's model is not a class name")
    if not isinstance(base, dict) or not isinstance(table, list) or len(table) > _MAX_ARRAYS:
        raise StateError("the header's base or array table is malformed")
    if not isinstance(scalars, dict) or len(scalars) > _MAX_ARRAYS:
        raise StateError("the header's scalars are malformed")
    for name, value in scalars.items():
        if not _NAME_RE.match(name) or "__" in name or type(value) not in (bool, int, float):
            raise StateError(f"scalar {name[:60]!r} is not a named bool, int or float")
    return model, base, scalars, table


def _array_entry(entry, seen: dict) -> tuple:
    if not (isinstance(entry, list) and len(entry) == 3 and isinstance(entry[0], str)
            and isinstance(entry[1], str) and isinstance(entry[2], list)):
        raise StateError(f"array table entry {str(entry)[:60]!r} is not [name, dtype, shape]")
    name, dtype, shape = entry
    if not _NAME_RE.match(name) or "__" in name or len(name) > 200 or name in seen:
        raise StateError(f"array name {name[:60]!r} is not a new dotted attribute path")
    if dtype not in _STATE_DTYPES:
        raise StateError(f"array {name!r} has dtype {dtype[:20]!r}; allowed: "
                         f"{', '.join(_STATE_DTYPES)}")
    if len(shape) > 3 or not all(type(d) is int and 0 <= d <= 10**7 for d in shape):
        raise StateError(f"array {name!r} has shape {str(shape)[:60]}: at most 3 "
                         "dimensions of 0 .. 1e7")
    return name, _STATE_DTYPES[dtype], shape


class _RefusedState:
    """What deserialisation gives for refused bytes: restoring it is refused, and its
    bytes (``REFUSED_PREFIX`` + reason) tell the FMI guard to answer fmi2Error."""

    __slots__ = ("reason",)

    def __init__(self, reason: str):
        self.reason = reason


def _resolve(obj, path: str):
    """The object at a dotted attribute path, or None where a link is missing or None."""
    for part in path.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


def _assign(obj, path: str, value) -> None:
    parent, _, name = path.rpartition(".")
    setattr(_resolve(obj, parent) if parent else obj, name, value)


def _check_base(base: dict, n_values: int) -> dict:
    """The glue's own state fields, type by type (JSON gives data, never objects)."""
    keys = {"built", "initialized", "init_error", "invalid", "pending", "start_time", "stop_time",
            "tolerance"}
    if set(base) != keys:
        raise StateError(f"base fields {sorted(base)[:10]}, expected {sorted(keys)}")

    def text(x, what):
        if not isinstance(x, str) or len(x) > _MAX_TEXT:
            raise StateError(f"{what} is not a text of at most {_MAX_TEXT} characters")
        return x

    def number(x, what, optional=False):
        if optional and x is None:
            return None
        if type(x) not in (int, float) or not math.isfinite(x):
            raise StateError(f"{what} = {str(x)[:30]} is not a finite number")
        return float(x)

    if type(base["initialized"]) is not bool or type(base["built"]) is not bool:
        raise StateError("base fields built and initialized must be bools")
    invalid = base["invalid"]
    if not isinstance(invalid, dict) or len(invalid) > n_values:
        raise StateError("base field invalid is not a map of value references")
    checked = {}
    for key, msg in invalid.items():
        if not (key.isascii() and key.isdigit() and int(key) < n_values):
            raise StateError(f"invalid value reference {key[:20]!r}: 0 .. {n_values - 1}")
        checked[int(key)] = text(msg, f"message of value reference {key}")
    pending = base["pending"]
    if not isinstance(pending, list) or len(pending) > 1000:
        raise StateError("base field pending is not a list of at most 1000 messages")
    return {
        "built": base["built"], "_initialized": base["initialized"],
        "_init_error": None if base["init_error"] is None
        else text(base["init_error"], "init_error"),
        "_invalid": checked,
        "_pending": [text(m, "a pending message") for m in pending],
        "start_time": number(base["start_time"], "start_time"),
        "stop_time": number(base["stop_time"], "stop_time", optional=True),
        "tolerance": number(base["tolerance"], "tolerance", optional=True),
    }


class GuardedSlave(Fmi2Slave):
    """pythonfmu slave base class that validates inputs and never lets an exception escape.

    Subclasses register variables in ``__init__`` with the ``add_*`` helpers (each returns the
    value reference), implement :meth:`step` and optionally :meth:`initialize` /
    :meth:`finalize`.  All variable values live in one float array, :attr:`values`, indexed by
    value reference (integers and booleans are stored as floats), so a slave reads and writes
    whole groups at once, e.g. ``self.values[self.vr_out] = model(self.values[self.vr_in])``.

    Attributes
    ----------
    values : numpy.ndarray
        Current value of every variable, indexed by value reference.
    start_time, stop_time, tolerance : float or None
        As passed to ``fmi2SetupExperiment``.
    default_stop_time, default_step_size : float or None
        Class attributes written to ``<DefaultExperiment>`` (start time 0).
    max_step_s : float
        Class attribute: the longest communication step accepted [s].
    check_outputs_finite : bool
        Class attribute; if True a step that leaves a non-finite Real output is discarded.
    """

    default_stop_time: float | None = None
    default_step_size: float | None = None
    check_outputs_finite: bool = True
    max_step_s: float = MAX_STEP_S

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        _register_entry_points(cls)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defer_signals_in_fmu()
        self.values = np.zeros(0)
        self._meta: list[tuple] = []  # per vr: (name, kind, causality, variability, lo, hi)
        # per kind: accepted [lo, hi] per vr as plain lists (fast); NaN = not settable as this kind
        self._set_lo: tuple[list, list, list] = ([], [], [])
        self._set_hi: tuple[list, list, list] = ([], [], [])
        self._get_cache: tuple[dict, dict, dict] = ({}, {}, {})
        self._set_cache: tuple[dict, dict, dict] = ({}, {}, {})  # valid [lo, hi] per vr tuple
        self._out_real = np.zeros(0, dtype=np.intp)
        self._invalid: dict[int, str] = {}  # sticky: vr -> message
        self._pending: list[str] = []  # one-shot errors for the next doStep
        self._init_error: str | None = None
        self._initialized = False
        self.start_time, self.stop_time, self.tolerance = 0.0, None, None
        if self.default_stop_time is not None or self.default_step_size is not None:
            self.default_experiment = DefaultExperiment(
                start_time=0.0, stop_time=self.default_stop_time, step_size=self.default_step_size
            )

    # ------------------------------------------------------------------ registration
    def _add(self, kind, name, description, causality, variability, start, lo, hi) -> int:
        lo = -math.inf if lo is None else float(lo)
        hi = math.inf if hi is None else float(hi)
        start = float(start)
        if not (max(lo, -_FMAX) <= start <= min(hi, _FMAX)):
            raise ValueError(
                f"{name}: start value {_fmt(start)} outside allowed range [{_fmt(lo)}, {_fmt(hi)}]"
            )
        vr = len(self.vars)
        self.values = np.append(self.values, start)
        for k in range(3):
            settable = k == kind and causality != Fmi2Causality.output
            self._set_lo[k].append(max(lo, -_FMAX) if settable else math.nan)
            self._set_hi[k].append(min(hi, _FMAX) if settable else math.nan)
        if causality == Fmi2Causality.output and kind == REAL:
            self._out_real = np.append(self._out_real, vr)
        self._meta.append((name, kind, causality.name, variability.name, lo, hi))
        cast = (float, int, bool)[kind]
        var = _VAR_CLASSES[kind](
            name,
            causality=causality,
            variability=variability,
            description=description,
            getter=lambda: cast(self.values[vr]),
            setter=lambda v: self.values.__setitem__(vr, float(v)),
        )
        self.register_variable(var)
        assert var.value_reference == vr
        return vr

    def add_input_real(self, name, description, start=0.0, lo=None, hi=None) -> int:
        """Register a continuous Real input; ``description`` ends with ``[unit]``."""
        return self._add(
            REAL, name, description, Fmi2Causality.input, Fmi2Variability.continuous, start, lo, hi
        )

    def add_output_real(self, name, description, start=0.0) -> int:
        """Register a continuous Real output (``start`` is its value before the first step)."""
        return self._add(
            REAL, name, description, Fmi2Causality.output, Fmi2Variability.continuous,
            start, None, None,
        )

    def add_parameter_real(self, name, description, default, lo=None, hi=None, tunable=False):
        """Register a Real parameter (fixed unless ``tunable``), range-checked on set."""
        var = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        return self._add(REAL, name, description, Fmi2Causality.parameter, var, default, lo, hi)

    def add_input_integer(self, name, description, start=0, lo=None, hi=None) -> int:
        """Register a discrete Integer input."""
        return self._add(
            INTEGER, name, description, Fmi2Causality.input, Fmi2Variability.discrete,
            start, lo, hi,
        )

    def add_output_integer(self, name, description, start=0) -> int:
        """Register a discrete Integer output."""
        return self._add(
            INTEGER, name, description, Fmi2Causality.output, Fmi2Variability.discrete,
            start, None, None,
        )

    def add_parameter_integer(self, name, description, default, lo=None, hi=None, tunable=False):
        """Register an Integer parameter (fixed unless ``tunable``)."""
        var = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        return self._add(INTEGER, name, description, Fmi2Causality.parameter, var, default, lo, hi)

    def add_input_boolean(self, name, description, start=False) -> int:
        """Register a discrete Boolean input."""
        return self._add(
            BOOLEAN, name, description, Fmi2Causality.input, Fmi2Variability.discrete,
            start, 0, 1,
        )

    def add_output_boolean(self, name, description, start=False) -> int:
        """Register a discrete Boolean output."""
        return self._add(
            BOOLEAN, name, description, Fmi2Causality.output, Fmi2Variability.discrete,
            start, None, None,
        )

    def add_parameter_boolean(self, name, description, default, tunable=False) -> int:
        """Register a Boolean parameter (fixed unless ``tunable``)."""
        var = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        return self._add(BOOLEAN, name, description, Fmi2Causality.parameter, var, default, 0, 1)

    def add_vector(self, add, names, descriptions, *args, **kwargs) -> slice:
        """Register several variables with ``add`` (e.g. ``self.add_input_real``) at consecutive
        value references and return them as a slice, so ``self.values[sl]`` is a cheap view.

        ``descriptions`` is a list or one string used for all; other arguments go to ``add``.
        """
        if isinstance(descriptions, str):
            descriptions = [descriptions] * len(names)
        vrs = [add(n, d, *args, **kwargs) for n, d in zip(names, descriptions, strict=True)]
        return slice(vrs[0], vrs[-1] + 1) if vrs else slice(0, 0)

    # ------------------------------------------------------------------ hooks for subclasses
    def initialize(self) -> None:
        """Compute the initial state and outputs from the current values; must be repeatable.

        Called at enterInitializationMode (so that masters reading the initial unknowns
        in Initialization Mode see the initial state; an exception there is ignored)
        and at exitInitializationMode once all parameters and inputs are valid (an
        exception there is logged and every doStep is refused).
        """

    @abstractmethod
    def step(self, current_time: float, step_size: float) -> bool | None:
        """Advance the model by ``step_size``; return False to discard the step."""

    def finalize(self) -> None:
        """Called at fmi2Terminate."""

    # ------------------------------------------------------------------ logging helpers
    def log_error(self, msg: str) -> None:
        """Queue an fmi2Error-status message for the host's logger (always UTF-8 safe)."""
        self.log(msg.encode("utf-8", "replace").decode("utf-8"), Fmi2Status.error)

    def _log_exception(self, where: str) -> str:
        text = f"{where} raised:\n{traceback.format_exc()}"
        self.log_error(text)
        return text

    # ------------------------------------------------------------------ FMI: lifecycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        """fmi2SetupExperiment: keep the start time, stop time and tolerance."""
        self.start_time, self.stop_time, self.tolerance = start_time, stop_time, tolerance

    def enter_initialization_mode(self):
        """fmi2EnterInitializationMode: compute the initial state from the values set so far."""
        # The outputs are initial unknowns: a master may read them in Initialization
        # Mode (libcosim propagates outputs to inputs there, before it leaves it), and
        # must then get the initial state, not the start values (0 K). Compute it from
        # the values set so far; exitInitializationMode recomputes it from the final
        # values and is where any problem is reported, so nothing is logged here.
        if self._invalid:
            return
        try:
            self.initialize()
        except Exception:  # noqa: BLE001 - reported by exitInitializationMode
            pass

    def exit_initialization_mode(self):
        """fmi2ExitInitializationMode: freeze fixed parameters, validate, initialise."""
        try:
            self._initialized = True
            self._set_lo, self._set_hi = self._settable_bounds(True)
            for cache in self._set_cache:  # the bounds of fixed parameters just changed
                cache.clear()
            if self._invalid:
                self._init_error = "initialization refused: " + "; ".join(self._invalid.values())
                self.log_error(self._init_error)
                return
            self.initialize()
        except BaseException:
            self._init_error = self._log_exception("initialize()")

    def do_step(self, current_time, step_size):
        """fmi2DoStep: step the model; False (fmi2Discard) for refused values or failures."""
        defer_signals_in_fmu()
        try:
            if self._init_error or self._invalid or self._pending:
                reasons = [self._init_error] if self._init_error else []
                reasons += list(self._invalid.values()) + self._pending
                self._pending = []
                self.log_error(
                    f"doStep(t={_fmt(current_time)}) refused (fmi2Discard): " + "; ".join(reasons)
                )
                return False
            if not step_size <= self.max_step_s:  # the guard refuses it first
                self.log_error(f"doStep(t={_fmt(current_time)}) refused (fmi2Discard): "
                               f"communicationStepSize = {_fmt(step_size)} s is longer "
                               f"than this FMU's maximum {_fmt(self.max_step_s)} s")
                return False
            if self.step(current_time, step_size) is False:
                return False
            # inputs/parameters are known finite here, so one sum screens all outputs
            if self.check_outputs_finite and not math.isfinite(self.values.sum()):
                out = self.values[self._out_real]
                if not np.isfinite(out).all():
                    bad = self._out_real[~np.isfinite(out)]
                    names = ", ".join(f"'{self._meta[v][0]}'" for v in bad[:10])
                    self.log_error(
                        f"doStep(t={_fmt(current_time)}) produced non-finite outputs: {names}"
                    )
                    return False
            return True
        except BaseException:
            self._log_exception(f"doStep(t={current_time!r}, h={step_size!r})")
            return False

    def terminate(self):
        """fmi2Terminate: call :meth:`finalize`."""
        try:
            self.finalize()
        except BaseException:
            self._log_exception("finalize()")

    # ------------------------------------------------------------------ FMI: get
    def _get(self, kind: int, vrs: Sequence[int]) -> list:
        try:
            key = tuple(vrs)
            idx = self._get_cache[kind].get(key)
            if idx is None:
                idx = self._check_get(kind, key)
            vals = self.values[idx]
            if kind == REAL:
                return vals.tolist()
            return (vals.astype(np.int64) if kind == INTEGER else vals != 0).tolist()
        except BaseException:
            self._pending.append(self._log_exception(f"get{_KIND_NAMES[kind]}({list(vrs)})"))
            return [(math.nan, 0, False)[kind]] * len(vrs)

    def _check_get(self, kind: int, key: tuple) -> np.ndarray:
        for vr in key:
            if not 0 <= vr < len(self._meta) or self._meta[vr][1] != kind:
                raise KeyError(f"valueReference {vr} is not a {_KIND_NAMES[kind]} variable")
        idx = np.array(key, dtype=np.intp)
        cache = self._get_cache[kind]
        if len(cache) > 1000:
            cache.clear()
        cache[key] = idx
        return idx

    def get_real(self, vrs):
        """fmi2GetReal of the value references ``vrs``."""
        return self._get(REAL, vrs)

    def get_integer(self, vrs):
        """fmi2GetInteger of the value references ``vrs``."""
        return self._get(INTEGER, vrs)

    def get_boolean(self, vrs):
        """fmi2GetBoolean of the value references ``vrs``."""
        return self._get(BOOLEAN, vrs)

    # ------------------------------------------------------------------ FMI: set
    def _set(self, kind: int, vrs: Sequence[int], values: Sequence) -> None:
        if len(vrs) > 16 and self._set_vector(kind, vrs, values):
            return
        try:
            lo, hi, store = self._set_lo[kind], self._set_hi[kind], self.values
            # plain-Python loop: faster than numpy fancy indexing for ~20 values
            # (vr < 0 happens: the wrapper passes vr >= 2**31 as a negative C int)
            for vr, v in zip(vrs, values, strict=True):
                if vr >= 0 and lo[vr] <= v <= hi[vr]:
                    store[vr] = v
                else:
                    raise ValueError  # NaN, out of range or not settable: per-element path below
            if self._invalid:
                for vr in vrs:
                    self._invalid.pop(vr, None)
        except BaseException:
            try:
                for vr, v in zip(vrs, values, strict=True):
                    self._set_one(kind, vr, v)
            except BaseException:
                self._pending.append(self._log_exception(f"set{_KIND_NAMES[kind]}"))

    def _set_vector(self, kind: int, vrs: Sequence[int], values: Sequence) -> bool:
        """Fast path for long vectors: True if all values were valid and stored.

        Anything unusual (a bad value, an unknown vr) returns False so the
        element-wise path reports it.
        """
        try:
            key = tuple(vrs)
            hit = self._set_cache[kind].get(key)
            if hit is None:
                idx = np.array(key, dtype=np.intp)
                if idx.min() < 0 or idx.max() >= len(self._meta):
                    return False
                lo = np.array(self._set_lo[kind])[idx]
                hi = np.array(self._set_hi[kind])[idx]
                # Booleans arrive as True/False: only settability needs checking,
                # and that is known here once and for all.
                skip_range = kind == BOOLEAN and not np.isnan(lo).any()
                if len(self._set_cache[kind]) > 1000:
                    self._set_cache[kind].clear()
                hit = self._set_cache[kind][key] = (idx, lo, hi, skip_range)
            idx, lo, hi, skip_range = hit
            x = np.fromiter(values, dtype=float, count=len(idx))
            if not (skip_range or ((lo <= x).all() and (x <= hi).all())):
                return False
            self.values[idx] = x
            if self._invalid:
                for vr in key:
                    self._invalid.pop(vr, None)
            return True
        except BaseException:
            return False

    def _set_one(self, kind: int, vr: int, v) -> None:
        if not 0 <= vr < len(self._meta):
            self._reject(f"valueReference {vr} does not exist")
            return
        name, vkind, causality, variability, lo, hi = self._meta[vr]
        if vkind != kind:
            self._reject(f"valueReference {vr} ('{name}') is {_KIND_NAMES[vkind]}, "
                         f"not {_KIND_NAMES[kind]}")
        elif causality == "output":
            self._reject(f"output '{name}' cannot be set")
        elif self._initialized and variability == "fixed":
            self._reject(f"fixed parameter '{name}' cannot be set after initialization")
        else:
            x = float(v)
            self.values[vr] = x
            if self._set_lo[kind][vr] <= x <= self._set_hi[kind][vr]:
                self._invalid.pop(vr, None)
                return
            rng = ("must be finite" if math.isinf(lo) and math.isinf(hi)
                   else f"allowed range [{_fmt(lo)}, {_fmt(hi)}]")
            msg = f"{causality} '{name}' = {_fmt(x)} is invalid: {rng}"
            self._invalid[vr] = msg
            self.log_error(msg)

    def _reject(self, msg: str) -> None:
        self._pending.append(msg)
        self.log_error(msg)

    def set_real(self, vrs, values):
        """fmi2SetReal: store checked values (a refused one makes the next doStep discard)."""
        self._set(REAL, vrs, values)

    def set_integer(self, vrs, values):
        """fmi2SetInteger: store checked values (a refused one makes the next doStep discard)."""
        self._set(INTEGER, vrs, values)

    def set_boolean(self, vrs, values):
        """fmi2SetBoolean: store checked values (a refused one makes the next doStep discard)."""
        self._set(BOOLEAN, vrs, values)

    def get_string(self, vrs):
        """fmi2GetString: there are no String variables; refused."""
        self._pending.append(f"getString({list(vrs)}): no String variables")
        self.log_error(self._pending[-1])
        return [""] * len(vrs)

    def set_string(self, vrs, values):
        """fmi2SetString: there are no String variables; refused."""
        self._reject(f"setString({list(vrs)}): no String variables")

    # ------------------------------------------------------------------ FMI: FMU state
    # The model description says canGetAndSetFMUstate and canSerializeFMUstate. A state
    # is plain data: the values of every variable, the glue's own flags and messages,
    # and the slave's declared state attributes (``state_leaves``: arrays and scalars by
    # dotted path). Everything else an instance holds (models, matrices, parameter
    # records) is derived, and a restore rebuilds it with the slave's own
    # :meth:`initialize` from the restored values, so nothing of an object's type or
    # code ever comes from a state. The C guard in front of pythonfmu adds the FMI phase
    # and communication time.

    #: Dotted paths of the attributes that change during a run (arrays or scalars); a
    #: path under an attribute that is None (an optional part) is left out of a state.
    state_leaves: tuple[str, ...] = ()
    #: Of those, the ones that may hold NaN or infinity (``never`` times, running minima).
    state_nonfinite: frozenset[str] = frozenset()
    #: The attribute that is not None once :meth:`initialize` has run (the slave's model).
    state_built: str | None = None

    def _state_initialize_values(self, state: FmuState) -> np.ndarray:
        """The values :meth:`initialize` must see to rebuild what ``state`` ran with
        (by default the state's values; a slave whose tunable parameters changed since
        they were last applied substitutes the applied ones)."""
        return state.arrays["values"]

    def _get_fmu_state(self) -> FmuState:
        arrays, scalars = {"values": self.values.copy()}, {}
        built = self.state_built is not None and getattr(self, self.state_built) is not None
        for path in self.state_leaves if built else ():
            value = _resolve(self, path)
            if isinstance(value, np.ndarray):
                arrays[path] = value.copy()
            elif value is not None:
                scalars[path] = value.item() if isinstance(value, np.generic) else value
        base = {
            "built": built, "initialized": self._initialized, "init_error": self._init_error,
            "invalid": {str(k): v for k, v in self._invalid.items()},
            "pending": list(self._pending), "start_time": float(self.start_time),
            "stop_time": self.stop_time, "tolerance": self.tolerance,
        }
        return FmuState(type(self).__name__, copy.deepcopy(base), arrays, scalars)

    def _restored(self, state: FmuState) -> dict:
        """The attributes ``state`` restores, checked field by field against a copy of
        this instance rebuilt from the state's values; raises :class:`StateError` and
        changes nothing of this instance when anything does not fit."""
        if not isinstance(state, FmuState):
            raise StateError(getattr(state, "reason", "not a state of this FMU"))
        if state.model != type(self).__name__:
            raise StateError(f"it was taken from a {state.model[:60]!r}, this is a "
                             f"{type(self).__name__!r}")
        values = state.arrays.get("values")
        if values is None or values.dtype != np.float64 or values.shape != self.values.shape:
            raise StateError(f"its values are not {self.values.size} float64 numbers")
        base = _check_base(state.base, values.size)
        built = base.pop("built")
        if not built and (len(state.arrays) > 1 or state.scalars):
            raise StateError("a state taken before initialisation holds model attributes")
        self._check_values(values, base["_invalid"])
        scratch = copy.copy(self)
        scratch.__dict__.update(base)
        scratch._set_lo, scratch._set_hi = self._settable_bounds(base["_initialized"])
        leaves = set(state.arrays) - {"values"} | set(state.scalars)
        if built:
            scratch.values = self._state_initialize_values(state).copy()
            try:
                scratch.initialize()
            except Exception as err:  # noqa: BLE001 - the state's parameters are refused
                raise StateError(f"its parameters do not initialise this FMU ({err})") from None
            expected = {p for p in self.state_leaves if _resolve(scratch, p) is not None}
            if leaves != expected:
                raise StateError("its state attributes differ from this FMU's: "
                                 f"missing {sorted(expected - leaves)[:5]}, "
                                 f"unknown {sorted(leaves - expected)[:5]}")
            for path in sorted(leaves):
                _assign(scratch, path, self._checked_leaf(scratch, state, path))
        scratch.values = values.copy()
        return {k: v for k, v in vars(scratch).items() if k not in _NOT_STATE}

    def _check_values(self, values: np.ndarray, invalid: dict) -> None:
        """Every value inside its variable's range, finite unless the host set it
        invalid or it is an output."""
        for vr, (name, kind, causality, _, lo, hi) in enumerate(self._meta):
            x = values[vr]
            if causality == "output" or vr in invalid:
                continue
            if not (max(lo, -_FMAX) <= x <= min(hi, _FMAX)) or (
                    kind != REAL and x != int(x)):
                raise StateError(f"value of '{name}' = {_fmt(x)} is outside its range "
                                 f"[{_fmt(lo)}, {_fmt(hi)}]")

    def _checked_leaf(self, scratch, state: FmuState, path: str):
        template = _resolve(scratch, path)
        if path in state.arrays:
            value = state.arrays[path]
            if not isinstance(template, np.ndarray) or value.dtype != template.dtype or \
                    value.shape != template.shape:
                want = (f"{template.dtype.str} {template.shape}"
                        if isinstance(template, np.ndarray) else type(template).__name__)
                raise StateError(f"{path} is {value.dtype.str} {value.shape}, expected {want}")
            finite = value.dtype.kind != "f" or np.isfinite(value).all()
        else:
            value = state.scalars[path]
            kind = type(template.item() if isinstance(template, np.generic) else template)
            if type(value) is not kind and not (kind is float and type(value) is int):
                raise StateError(f"{path} is a {type(value).__name__}, expected {kind.__name__}")
            value = kind(value)
            finite = kind is not float or math.isfinite(value)
        if not finite and path not in self.state_nonfinite:
            raise StateError(f"{path} holds a value that is not finite")
        return value

    def _settable_bounds(self, initialized: bool) -> tuple[tuple, tuple]:
        """Accepted ``[lo, hi]`` per kind and value reference (NaN: not settable as that
        kind); fixed parameters are not settable once initialised."""
        lo, hi = ([], [], []), ([], [], [])
        for _, kind, causality, variability, v_lo, v_hi in self._meta:
            for k in range(3):
                settable = (k == kind and causality != "output"
                            and not (initialized and variability == "fixed"))
                lo[k].append(max(v_lo, -_FMAX) if settable else math.nan)
                hi[k].append(min(v_hi, _FMAX) if settable else math.nan)
        return lo, hi

    def _set_fmu_state(self, state):
        try:
            restored = self._restored(state)
        except StateError as err:
            self._reject(f"fmi2SetFMUstate: not a state of this FMU ({err}); nothing restored")
            return
        self.__dict__.update(restored)
        for cache in self._set_cache:  # settable bounds depend on the restored phase
            cache.clear()

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        if isinstance(state, _RefusedState):
            return REFUSED_PREFIX + state.reason.encode("utf-8", "replace")
        return state.to_bytes()

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes):
        """Read serialised bytes as data and check them whole against a new instance of
        this class (pythonfmu calls this on the class); refused bytes give a state that
        restores nothing and that the FMI guard answers with fmi2Error."""
        try:
            state = FmuState.from_bytes(data)
            if state.model != cls.__name__:  # before building anything
                raise StateError(f"it was taken from a {state.model[:60]!r}, this is a "
                                 f"{cls.__name__!r}")
            cls(instance_name="state-check", resources="", visible=False)._restored(state)
            return state
        except StateError as err:
            return _RefusedState(str(err))
        except Exception as err:  # noqa: BLE001 - never an exception into pythonfmu
            return _RefusedState(f"{type(err).__name__}: {err}")


_register_entry_points(Fmi2Slave)
_register_entry_points(GuardedSlave)
