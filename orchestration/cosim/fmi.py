"""A thin, checked and fast handle on one FMI 2.0 co-simulation instance (over fmpy).

Every FMI call goes through fmpy's ``FMU2Slave``; a status of discard or
worse becomes :class:`FmuCallError`, which names the instance, the call and
the status and carries the messages the FMU logged. Groups of variables are
bound once to preallocated ctypes arrays (:class:`Port`), so a step moves
values with no per-call list or array building: fmpy's convenience
``getReal``/``setReal`` rebuild their ctypes arrays on every call, which
costs more than the plant's physics.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterable, Sequence
from ctypes import byref
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
)
from fmpy.logging import addLoggerProxy

STATUS_NAMES = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_CTYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}


#: Log receivers of live instances by instance name. fmpy's native logger proxy
#: (needed to format the FMU's variadic messages) keeps a single process-wide
#: target: a second ``addLoggerProxy`` re-targets every FMU in the process, and
#: if that target is freed the next message crashes the host. So one callback,
#: created once and never freed, serves every instance and routes by name; any
#: other code in the process should use :func:`shared_callbacks` and
#: :func:`add_log_sink` too.
_SINKS: dict[str, object] = {}
_CALLBACKS = None


def _route_message(env, instance, status, category, message):
    name = instance.decode("utf-8", "replace") if instance else ""
    text = message.decode("utf-8", "replace") if message else ""
    sink = _SINKS.get(name)
    if sink is not None:
        sink(status, text)


def add_log_sink(instance_name: str, sink) -> None:
    """Route the messages of FMU instance ``instance_name`` to ``sink(status, text)``."""
    if instance_name in _SINKS:
        raise ValueError(f"an FMU instance named {instance_name!r} is already open: "
                         "instance names must be unique (they route the FMU log)")
    _SINKS[instance_name] = sink


def remove_log_sink(instance_name: str) -> None:
    """Stop routing the messages of ``instance_name``."""
    _SINKS.pop(instance_name, None)


def shared_callbacks():
    """The process-wide ``fmi2CallbackFunctions`` (see the note on :data:`_SINKS`)."""
    return _shared_callbacks()


def _shared_callbacks():
    global _CALLBACKS
    if _CALLBACKS is None:
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_route_message)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        _CALLBACKS = cb
    return _CALLBACKS


class FmuCallError(RuntimeError):
    """An FMI call returned discard, error or fatal (or could not be made)."""

    def __init__(self, instance: str, call: str, status: int | None, messages: Sequence[str]):
        self.instance, self.call, self.status = instance, call, status
        self.messages = list(messages)
        what = f" returned {STATUS_NAMES.get(status, status)}" if status is not None else ""
        text = f"FMU instance '{instance}': {call}{what}"
        if self.messages:
            text += "; the FMU logged:\n  " + "\n  ".join(self.messages[-10:])
        super().__init__(text)


class Port:
    """Preallocated buffers for a fixed group of variables of one type.

    ``values`` is a numpy view on the ctypes value array: write into it and
    call :meth:`push`, or call :meth:`pull` and read it.
    """

    def __init__(self, inst: FmuInstance, names: Sequence[str], kind: str):
        self.inst, self.names, self.kind = inst, list(names), kind
        vrs = [inst.value_reference(n, kind) for n in self.names]
        n = len(vrs)
        self._vr = (fmi2ValueReference * n)(*vrs)
        self._buf = (_CTYPES[kind] * n)()
        self._n = n
        self.values = np.ctypeslib.as_array(self._buf)
        self._get = inst.raw(f"fmi2Get{kind}")
        self._set = inst.raw(f"fmi2Set{kind}")

    def pull(self) -> np.ndarray:
        """Read the variables from the FMU into :attr:`values` and return it."""
        self.inst.call(f"get{self.kind}", self._get, self.inst.fmu.component,
                       self._vr, self._n, self._buf)
        return self.values

    def push(self, values=None) -> None:
        """Write ``values`` (or the current :attr:`values`) to the FMU."""
        if values is not None:
            self.values[:] = values
        self.inst.call(f"set{self.kind}", self._set, self.inst.fmu.component,
                       self._vr, self._n, self._buf)


class FmuInstance:
    """One instantiated co-simulation FMU.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.
    instance_name : str
        Name used in messages and passed to ``fmi2Instantiate``.
    unzip_dir : Path, optional
        An existing extraction of the FMU to share between instances; by
        default the FMU is extracted to a temporary folder removed by
        :meth:`close`.
    """

    def __init__(self, path: Path, instance_name: str, unzip_dir: Path | None = None):
        self.path, self.name = Path(path), instance_name
        self.messages: list[str] = []
        self.md = read_model_description(str(self.path))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self._instantiated = self._initialised = self._sink_registered = False
        self._own_dir = unzip_dir is None
        if unzip_dir is None:
            self.unzip_dir = Path(tempfile.mkdtemp(prefix="fmu_"))
        else:
            self.unzip_dir = Path(unzip_dir)
        # from here on, any failure (a bad zip, a library that does not load, a refused
        # instantiation, an interrupt) removes the folder made above
        try:
            if self._own_dir:
                extract(str(self.path), str(self.unzip_dir))
            self.fmu = FMU2Slave(
                guid=self.md.guid,
                unzipDirectory=str(self.unzip_dir),
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=instance_name,
            )
            self._callbacks = self._make_callbacks()
            try:
                self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
            except Exception as exc:  # fmpy raises a bare Exception on NULL
                raise FmuCallError(self.name, "fmi2Instantiate", None, self.messages) from exc
        except BaseException:
            self.close()
            raise
        self._instantiated = True
        self._do_step = self.raw("fmi2DoStep")

    def _make_callbacks(self):
        messages = self.messages
        add_log_sink(self.name, lambda status, text: messages.append(
            f"[{STATUS_NAMES.get(status, status)}] {text}"))
        self._sink_registered = True
        return _shared_callbacks()

    # ---------------------------------------------------------------- calls
    def raw(self, function: str):
        """fmpy's ctypes function ``function`` of this FMU's library.

        fmpy configures argument and result types on ``FMU2Slave.dll`` when it
        loads the library; calling them directly skips fmpy's per-call logging
        wrapper (about 9 us a call). :meth:`call` checks every status.
        """
        return getattr(self.fmu.dll, function)

    def call(self, what: str, fn, *args):
        """Call ``fn(*args)`` and raise :class:`FmuCallError` on a status above warning."""
        try:
            status = fn(*args)
        except FMICallException as exc:
            raise FmuCallError(self.name, what, exc.status, self.messages) from None
        if isinstance(status, int) and status > 1:
            raise FmuCallError(self.name, what, status, self.messages)
        return status

    def value_reference(self, name: str, kind: str | None = None) -> int:
        """Value reference of ``name``, checking that it exists (and its type)."""
        try:
            var = self.variables[name]
        except KeyError:
            raise KeyError(f"{self.path.name} has no variable {name!r}") from None
        if kind is not None and var.type != kind:
            raise TypeError(f"{self.path.name}: {name!r} is {var.type}, not {kind}")
        return var.valueReference

    def port(self, names: Iterable[str], kind: str = "Real") -> Port:
        """Bind a group of variables of one type to preallocated buffers."""
        return Port(self, list(names), kind)

    def set_values(self, values: dict) -> None:
        """Set variables of any type by name (parameters before or during a run)."""
        for kind in ("Real", "Integer", "Boolean"):
            names = [n for n in values if self.variables[n].type == kind]
            if names:
                self.port(names, kind).push([values[n] for n in names])
        unknown = [n for n in values if n not in self.variables]
        if unknown:
            raise KeyError(f"{self.path.name} has no variables {unknown}")

    def get_values(self, names: Sequence[str]) -> dict:
        """Current values of variables of any type, by name."""
        out = {}
        for kind in ("Real", "Integer", "Boolean"):
            sel = [n for n in names if self.variables[n].type == kind]
            if sel:
                out.update(zip(sel, self.port(sel, kind).pull().tolist(), strict=True))
        return {n: out[n] for n in names}

    def initialize(self, start_time: float = 0.0, stop_time: float | None = None,
                   parameters: dict | None = None) -> None:
        """setupExperiment, enter initialisation, set ``parameters``, exit initialisation."""
        fmu = self.fmu
        self.call("fmi2SetupExperiment", fmu.fmi2SetupExperiment, fmu.component,
                  0, 0.0, start_time, stop_time is not None,
                  0.0 if stop_time is None else stop_time)
        self.call("fmi2EnterInitializationMode", fmu.fmi2EnterInitializationMode,
                  fmu.component)
        if parameters:
            self.set_values(parameters)
        logged_before = len(self.messages)
        self.call("fmi2ExitInitializationMode", fmu.fmi2ExitInitializationMode, fmu.component)
        self._initialised = True
        # pythonfmu cannot return an error status from initialisation; the project's
        # FMUs log the refusal at error level instead, which is treated as a failure.
        errors = [m for m in self.messages[logged_before:] if m.startswith("[Error]")]
        if errors:
            raise FmuCallError(self.name, "fmi2ExitInitializationMode (status OK, but the "
                               "FMU logged errors)", None, errors)

    def do_step(self, t: float, h: float) -> None:
        """One communication step from ``t`` to ``t + h`` [s]."""
        self.call("fmi2DoStep", self._do_step, self.fmu.component, t, h, fmi2True)

    def close(self) -> None:
        """Terminate (if initialised) and free the instance; safe to call twice."""
        try:
            if self._instantiated:
                if self._initialised:
                    try:
                        self.fmu.fmi2Terminate(self.fmu.component)
                    except FMICallException:
                        pass  # the instance is freed below whatever terminate says
                self.fmu.fmi2FreeInstance(self.fmu.component)
        finally:
            self._instantiated = self._initialised = False
            if getattr(self, "_sink_registered", False):
                remove_log_sink(self.name)
                self._sink_registered = False
            if self._own_dir:
                shutil.rmtree(self.unzip_dir, ignore_errors=True)
                self._own_dir = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


__all__ = ["FmuCallError", "FmuInstance", "Port"]
