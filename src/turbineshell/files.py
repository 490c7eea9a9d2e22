"""Writing a file so that a reader never sees half of it.

Used by the FMU build (a rewritten ``.fmu``), the results of a run (CSV and
``summary.json``), the result caches and the ``.ssp`` package. Not bundled into the
FMUs: they write no files.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

__all__ = ["replaced_atomically"]


@contextlib.contextmanager
def replaced_atomically(path):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` in one
    rename, so a reader never sees half a file, and on failure it is removed.

    The temporary name carries the process id, so two processes writing the same
    file at once each rename a whole file (the last one wins).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
