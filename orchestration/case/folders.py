"""A run's results folder: one writer at a time, and complete or marked incomplete.

:func:`claimed_folder` makes the folder, takes its lock and checks it can be written
before any long work; :func:`results_folder` keeps an ``INCOMPLETE`` marker in it while
the results are written (``summary.json`` last), so that nothing half-written looks
complete. Used by ``run.py`` through :func:`orchestration.case.study.run_case`.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from orchestration.process import Interrupted
from turbineshell.files import (
    FolderInUse,
    FolderLock,
    make_folders,
    probe_folder,
    remove_created_folders,
    remove_stale_temporaries,
    temporary_path,
)

__all__ = ["FolderError", "check_writable_folder", "refuse_unwritable_out", "claimed_folder",
           "results_folder", "INCOMPLETE", "LOCK_NAME", "RESULT_FILES"]

#: The lock file of a results folder (:func:`claimed_folder`).
LOCK_NAME = ".lock"
#: Left in a run folder while its results are written: a folder is complete when it
#: has summary.json (written last) and no such file.
INCOMPLETE = "INCOMPLETE"
#: Every file a run writes into its folder (each through a temporary file beside it).
RESULT_FILES = ("timeseries.csv", "summary.json", "profiles.png", "midspan.png", INCOMPLETE)
#: Longest path of a message that repeats it whole [characters].
_SHOWN_PATH_CHARS = 200



class FolderError(ValueError):
    """The results folder cannot be used: it cannot be created or written, or another
    run is writing it (a usage error: ``run.py`` exits 2)."""


def check_writable_folder(path: Path) -> None:
    """Refuse an output folder that exists as a file, or cannot be created or written,
    before any simulation runs (``ValueError`` naming it and why)."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise ValueError(f"--out {clip_path(path)} exists and is not a folder")
        existing = path
        while not existing.exists():
            existing = existing.parent
    except OSError as err:  # a name too long, ...
        raise ValueError(f"--out {clip_path(path)}: {err.strerror}") from None
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"--out {clip_path(path)}: {existing} is not a writable folder")


def refuse_unwritable_out(parser, path: Path) -> None:
    """A command's ``--out`` checked before its study runs: ``parser.error`` (exit 2, the
    message of :func:`check_writable_folder`) if the folder cannot be written."""
    try:
        check_writable_folder(path)
    except ValueError as err:
        parser.error(str(err))


def clip_path(path) -> str:
    """``path`` as a message repeats it: whole, or its beginning and its length."""
    text = str(path)
    if len(text) <= _SHOWN_PATH_CHARS:
        return text
    return f"{text[:_SHOWN_PATH_CHARS - 3]}... ({len(text)} characters)"


def shown_path(path: Path) -> str:
    """``path`` relative to the working directory when it is below it (as typed)."""
    try:
        return clip_path(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, RuntimeError, OSError):  # not below it; a symlink loop; ...
        return clip_path(path)


@contextlib.contextmanager
def claimed_folder(out_dir: Path, label: str, command: str = ""):
    """Hold ``out_dir`` as the one writer of its results for the block.

    Creates the folder (``mkdir -p``), takes its lock (:class:`~turbineshell.files.
    FolderLock` on ``<out_dir>/.lock``, naming this process and ``command``), checks
    that a file as long-named as the longest the run writes can be created there, and
    removes the temporary files of writers that are no longer alive
    (:func:`~turbineshell.files.remove_stale_temporaries`). Afterwards the lock file
    goes, and so do the folders it created if nothing was written into them (an
    interrupted or failed run leaves no empty folder behind).

    Parameters
    ----------
    out_dir : Path
        The results folder.
    label : str
        How messages name it, e.g. ``"--out /tmp/x"``.
    command : str
        The command line written into the lock file for a refused second run.

    Raises
    ------
    FolderError
        One line naming the folder and the operating system's reason, or the pid of the
        run that holds it.
    """
    try:
        created = make_folders(out_dir)
    except OSError as err:
        where = err.filename if err.filename not in (None, str(out_dir)) else None
        raise FolderError(f"{label}: cannot create the folder"
                          + (f" {clip_path(where)}" if where else "")
                          + f": {err.strerror or err}") from None
    lock = FolderLock(Path(out_dir) / LOCK_NAME, command)
    try:
        try:
            lock.acquire()
        except FolderInUse as busy:
            by = f"pid {busy.pid}" if busy.pid is not None else "a process starting up"
            what = f", {busy.command[:57]}..." if len(busy.command) > 60 else (
                f", {busy.command}" if busy.command else "")
            raise FolderError(f"{label} is in use by another run ({by}{what}): wait for it "
                              "to finish or give another --out folder") from None
        except OSError as err:
            raise FolderError(f"{label}: cannot lock {LOCK_NAME} there: "
                              f"{err.strerror or err}") from None
        try:
            longest = max((temporary_path(Path(out_dir) / n).name for n in RESULT_FILES),
                          key=len)
            try:
                probe_folder(out_dir, longest)
            except OSError as err:
                raise FolderError(f"{label}: cannot create files there: "
                                  f"{err.strerror or err}") from None
            with contextlib.suppress(OSError):
                remove_stale_temporaries(out_dir)
            yield Path(out_dir)
        finally:
            lock.release()
    finally:
        remove_created_folders(created)


@contextlib.contextmanager
def results_folder(out_dir: Path):
    """Write a run's results into ``out_dir`` so that it is either complete or marked.

    The old ``summary.json`` goes first and an ``INCOMPLETE`` file stays until the
    block has finished (the block writes ``summary.json`` last). If an interrupt
    stops the block, the :class:`~orchestration.process.Interrupted` carries
    ``incomplete = out_dir`` for the message.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    marker = out_dir / INCOMPLETE
    marker.write_text("The results in this folder were being written when the run was "
                      "stopped: they are incomplete. Run the command again.\n")
    (out_dir / "summary.json").unlink(missing_ok=True)
    try:
        yield out_dir
    except Interrupted as stop:
        stop.incomplete = out_dir
        raise
    marker.unlink()
