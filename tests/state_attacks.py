"""Serialised FMU states that ran shell commands through the old pickle format
(issue 21): shared by the in-process and the fmpy tests of the state format."""

from __future__ import annotations

import os
import pickle
import struct
from pathlib import Path

import numpy as np


def _text(s: str) -> bytes:
    raw = s.encode()
    return pickle.SHORT_BINUNICODE + bytes([len(raw)]) + raw


def _call(module: str, qualname: str, *args: bytes) -> bytes:
    """A protocol-4 pickle that calls ``module.qualname(*args)`` (dotted names walk
    attributes: the first hole of the old restricted unpickler)."""
    tuple_op = {1: pickle.TUPLE1, 2: pickle.TUPLE2, 3: pickle.TUPLE3}[len(args)]
    return (pickle.PROTO + b"\x04" + _text(module) + _text(qualname) + pickle.STACK_GLOBAL
            + b"".join(args) + tuple_op + pickle.REDUCE)


class _Shell:
    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


def attacks(folder: Path) -> dict[str, bytes]:
    """Pickles that ``touch folder/ran`` when unpickled: through a dotted global name
    from numpy, through numpy's file writer and reader (a pickle inside a ``.npy``),
    and through a ``pickle.loads`` reachable from this package's modules."""
    marker = folder / "ran"
    shell = _call("numpy.lib._datasource", "os.system", _text(f"touch {marker}"))
    npy = folder / "payload.npy"
    np.save(npy, np.array([_Shell(f"touch {marker}")], dtype=object), allow_pickle=True)
    reader = _call("numpy", "load", _text(str(npy)), pickle.NONE, pickle.NEWTRUE)
    inner = pickle.BINBYTES + struct.pack("<I", len(shell + pickle.STOP)) + shell + pickle.STOP
    loads = _call("turbineshell.fmu.glue", "pickle.loads", inner)
    return {"dotted name": shell + pickle.STOP, "numpy reader": reader + pickle.STOP,
            "reachable pickle.loads": loads + pickle.STOP}
