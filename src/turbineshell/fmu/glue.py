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
not finite and > 0 and a ``currentCommunicationPoint`` other than the end of the previous
step with **fmi2Error** and a logged message, before any Python runs; it wraps FMU states
with its phase and time, and ignores a second ``fmi2FreeInstance``. What remains for this
class is what only the model knows: the values.

FMU states and signals
----------------------
``fmi2GetFMUstate`` copies everything of an instance that can change (:meth:`GuardedSlave.
_get_fmu_state`), so a restored state replays exactly; serialised states are pickles read
back by a restricted unpickler (numpy, this package, a few builtins). A Python signal
handler never runs inside an FMU call (:func:`defer_signals_in_fmu`): a Ctrl-C reaches the
host's own code as its KeyboardInterrupt, never as an FMI error.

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
import io
import math
import pickle
import re
import signal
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
_STATE_TAG = "turbineshell-fmu-state-1"
#: What a serialised state may contain: numpy arrays, this package's dataclasses and
#: models, builtins. Anything else in the bytes is refused, not imported.
_STATE_MODULES = ("numpy", "turbineshell", "collections", "copyreg", "_codecs")


class _StateUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module == "builtins" and name in ("slice", "range", "set", "frozenset",
                                             "complex", "bytearray"):
            return super().find_class(module, name)
        if module.split(".", 1)[0] in _STATE_MODULES:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"a serialised FMU state cannot contain {module}.{name}")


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
    check_outputs_finite : bool
        Class attribute; if True a step that leaves a non-finite Real output is discarded.
    """

    default_stop_time: float | None = None
    default_step_size: float | None = None
    check_outputs_finite: bool = True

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
            for vr, (_, kind, _, variability, _, _) in enumerate(self._meta):
                if variability == "fixed":
                    self._set_lo[kind][vr] = self._set_hi[kind][vr] = math.nan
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
    # is a deep copy of everything an instance holds that can change (values, model
    # state, fault latches, validation flags), so restoring it replays exactly; the C
    # guard in front of pythonfmu adds the FMI phase and communication time to it.
    def _get_fmu_state(self):
        saved = {k: v for k, v in vars(self).items() if k not in _NOT_STATE}
        return (_STATE_TAG, type(self).__name__, copy.deepcopy(saved))

    def _set_fmu_state(self, state):
        try:
            tag, owner, saved = state
            if tag == "invalid":
                raise ValueError(owner)
            if tag != _STATE_TAG or owner != type(self).__name__:
                raise ValueError(f"it was taken from a {owner!r}")
        except (TypeError, ValueError) as err:
            self._reject(f"fmi2SetFMUstate: not a state of this FMU ({err}); nothing restored")
            return
        self.__dict__.update(copy.deepcopy(saved))
        for cache in self._set_cache:  # settable bounds depend on the restored phase
            cache.clear()

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        try:
            return _StateUnpickler(io.BytesIO(data)).load()
        except Exception as err:  # noqa: BLE001 - refused by _set_fmu_state, with the reason
            return ("invalid", f"bytes not readable: {err}", None)


_register_entry_points(Fmi2Slave)
_register_entry_points(GuardedSlave)
