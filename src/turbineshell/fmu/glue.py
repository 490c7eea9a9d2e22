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

import math
import re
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

from turbineshell.fmu.signals import _Deferring, defer_signals_in_fmu, register_entry_points
from turbineshell.fmu.state import (
    _FMAX,
    REFUSED_PREFIX,
    STATE_MAGIC,
    STATE_VERSION,
    FmuState,
    SlaveStateMixin,
    StateError,
    _fmt,
)

__all__ = ["GuardedSlave", "parse_unit", "REAL", "INTEGER", "BOOLEAN", "MAX_STEP_S",
           "defer_signals_in_fmu", "FmuState", "StateError", "STATE_MAGIC", "STATE_VERSION",
           "REFUSED_PREFIX", "_Deferring"]

REAL, INTEGER, BOOLEAN = 0, 1, 2
_KIND_NAMES = ("Real", "Integer", "Boolean")
_VAR_CLASSES = (Real, Integer, Boolean)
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




class GuardedSlave(SlaveStateMixin, Fmi2Slave):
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
        register_entry_points(cls)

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


register_entry_points(Fmi2Slave)
register_entry_points(SlaveStateMixin)
register_entry_points(GuardedSlave)
