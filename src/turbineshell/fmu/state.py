"""FMU states as data: the versioned serialised format and its structural checks.

A serialised FMU state is a file an importing tool stores and reloads, so its bytes are
untrusted input. :class:`FmuState` is plain data (a JSON header and raw numeric arrays,
:meth:`FmuState.to_bytes`), read with ``json`` and ``numpy.frombuffer`` only (never
unpickled or evaluated). :meth:`FmuState.from_bytes` checks the structure (format,
version, sizes, names, dtypes, shapes); :class:`turbineshell.fmu.glue.GuardedSlave`
checks the content against an instance rebuilt from the state's values.
"""

from __future__ import annotations

import copy
import json
import math
import re
import struct

import numpy as np

__all__ = ["STATE_MAGIC", "STATE_VERSION", "REFUSED_PREFIX", "STATE_MAX_BYTES", "StateError",
           "FmuState", "RefusedState", "check_base", "resolve", "assign"]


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


class RefusedState:
    """What deserialisation gives for refused bytes: restoring it is refused, and its
    bytes (``REFUSED_PREFIX`` + reason) tell the FMI guard to answer fmi2Error."""

    __slots__ = ("reason",)

    def __init__(self, reason: str):
        self.reason = reason


def resolve(obj, path: str):
    """The object at a dotted attribute path, or None where a link is missing or None."""
    for part in path.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


def assign(obj, path: str, value) -> None:
    """Set the attribute at a dotted path (its parents must exist)."""
    parent, _, name = path.rpartition(".")
    setattr(resolve(obj, parent) if parent else obj, name, value)


def check_base(base: dict, n_values: int) -> dict:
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


#: The largest finite float [-] (a variable's unbounded range ends here).
_FMAX = float(np.finfo(float).max)
_REAL = 0  # turbineshell.fmu.glue.REAL


def _fmt(x: float) -> str:
    return f"{x:.10g}"


#: pythonfmu's own attributes and this class's lookup tables: built by the constructor,
#: the same in every state of an instance, so not part of an FMU state.
_NOT_STATE = frozenset({
    "vars", "instance_name", "resources", "visible", "log_queue", "guid", "author",
    "license", "version", "copyright", "modelName", "description", "default_experiment",
    "_meta", "_get_cache", "_set_cache", "_out_real",
})


class SlaveStateMixin:
    """FMU states of a :class:`turbineshell.fmu.glue.GuardedSlave`: taken as plain data,
    checked whole and restored; every other attribute is rebuilt by the slave's own
    ``initialize()`` from the state's values.

    The slave declares ``state_leaves``, ``state_nonfinite`` and ``state_built`` (see
    below) and provides ``values``, ``_meta``, ``_invalid``, ``_pending``,
    ``_set_cache``, ``_reject`` and ``_settable_bounds``.
    """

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
            value = resolve(self, path)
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
        base = check_base(state.base, values.size)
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
            expected = {p for p in self.state_leaves if resolve(scratch, p) is not None}
            if leaves != expected:
                raise StateError("its state attributes differ from this FMU's: "
                                 f"missing {sorted(expected - leaves)[:5]}, "
                                 f"unknown {sorted(leaves - expected)[:5]}")
            for path in sorted(leaves):  # copies: the model updates its arrays in place
                value = self._checked_leaf(scratch, state, path)
                assign(scratch, path, value.copy() if isinstance(value, np.ndarray) else value)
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
                    kind != _REAL and x != int(x)):
                raise StateError(f"value of '{name}' = {_fmt(x)} is outside its range "
                                 f"[{_fmt(lo)}, {_fmt(hi)}]")

    def _checked_leaf(self, scratch, state: FmuState, path: str):
        template = resolve(scratch, path)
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
        if isinstance(state, RefusedState):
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
            return RefusedState(str(err))
        except Exception as err:  # noqa: BLE001 - never an exception into pythonfmu
            return RefusedState(f"{type(err).__name__}: {err}")
