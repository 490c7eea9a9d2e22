"""Writing files so that a reader never sees half of one, and output folders that have
one writer at a time.

:func:`replaced_atomically` is used by the FMU build (a rewritten ``.fmu``), the results
of a run (CSV and ``summary.json``), the result caches and the ``.ssp`` package. The
folder helpers (:func:`make_folders`, :func:`probe_folder`, :class:`FolderLock`,
:func:`remove_stale_temporaries`) let a command check, before any long work, that its
output folder can be created and written, keep a second writer out, and clear the
temporary files a killed writer left. Not bundled into the FMUs: they write no files.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
from pathlib import Path

__all__ = ["replaced_atomically", "temporary_path", "TEMPORARY_NAME", "pid_alive",
           "remove_stale_temporaries", "make_folders", "remove_created_folders",
           "probe_folder", "FolderLock", "FolderInUse"]

#: Name of a temporary file of :func:`replaced_atomically`: ``.<name>.<pid>.tmp``.
TEMPORARY_NAME = re.compile(r"\.(?P<name>.+)\.(?P<pid>[0-9]{1,12})\.tmp", re.ASCII)


def temporary_path(path, pid: int | None = None) -> Path:
    """The temporary file beside ``path`` that :func:`replaced_atomically` writes.

    Parameters
    ----------
    path : path-like
        The file to be replaced.
    pid : int, optional
        Process id in the name (default: this process).

    Returns
    -------
    Path
        ``<folder>/.<name>.<pid>.tmp``.
    """
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid() if pid is None else pid}.tmp")


@contextlib.contextmanager
def replaced_atomically(path):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` in one
    rename, so a reader never sees half a file, and on failure it is removed.

    The temporary name carries the process id (:func:`temporary_path`), so two processes
    writing the same file at once each rename a whole file (the last one wins), and a
    temporary file left by a killed process can be told from a live one's
    (:func:`remove_stale_temporaries`).
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (a zombie counts; another user's process too).

    Parameters
    ----------
    pid : int
        Process id; 0, negative or beyond the system's range is never alive.

    Returns
    -------
    bool
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError, OSError):
        return False
    return True


def remove_stale_temporaries(folder) -> list[Path]:
    """Remove the temporary files of :func:`replaced_atomically` in ``folder`` whose
    writer is no longer alive (a write killed by SIGKILL or a power cut).

    Call it while holding the folder's :class:`FolderLock`: a file of a live process is
    kept whatever it is.

    Parameters
    ----------
    folder : path-like
        The folder (not searched recursively).

    Returns
    -------
    list of Path
        The files removed.
    """
    removed = []
    with os.scandir(folder) as entries:
        for entry in entries:
            m = TEMPORARY_NAME.fullmatch(entry.name)
            if not m or not entry.is_file(follow_symlinks=False) or pid_alive(int(m["pid"])):
                continue
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def make_folders(path) -> list[Path]:
    """``mkdir -p path``, returning the folders it created, outermost first (for
    :func:`remove_created_folders`). On failure the folders created so far are removed
    again and the ``OSError`` (with its ``filename``) is raised.

    Parameters
    ----------
    path : path-like
        The folder.

    Returns
    -------
    list of Path
        The folders that did not exist before.
    """
    path = Path(path)
    missing = []
    probe = path
    while not os.path.lexists(probe) and probe != probe.parent:
        missing.append(probe)
        probe = probe.parent
    created = []
    try:
        for folder in reversed(missing):
            os.mkdir(folder)
            created.append(folder)
        if not path.is_dir():  # a file, or a link that os.stat says why it is not one
            os.stat(path)
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(path))
    except OSError:
        remove_created_folders(created)
        raise
    return created


def remove_created_folders(created) -> None:
    """Remove the folders of :func:`make_folders` that are still empty, innermost first
    (a folder that holds anything is kept, and so are the folders above it)."""
    for folder in reversed(list(created)):
        try:
            os.rmdir(folder)
        except FileNotFoundError:  # never made (make_folders failed there) or gone
            continue
        except OSError:
            return


def probe_folder(folder, longest_name: str) -> None:
    """Create and remove a file in ``folder`` whose name is as long as ``longest_name``
    (the longest file the caller will write there), so that a folder that cannot take
    it fails now and not after the work.

    The probe is named like a temporary file of this process (``.probe___....<pid>.tmp``,
    see :data:`TEMPORARY_NAME`), so one left by a killed process is removed by
    :func:`remove_stale_temporaries`.

    Raises
    ------
    OSError
        As the operating system reports it (read-only, name too long, ...).
    """
    pid = str(os.getpid())
    width = max(len(longest_name) - len(pid) - len("..tmp"), len("probe"))
    path = Path(folder) / f".{'probe'.ljust(width, '_')}.{pid}.tmp"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
    try:
        os.close(fd)
    finally:
        os.unlink(path)


class FolderInUse(Exception):
    """Another process holds the folder's :class:`FolderLock`.

    Attributes
    ----------
    pid : int or None
        The holder's process id, as it wrote it (None if not yet written).
    command : str
        The holder's command line, as it wrote it (may be empty).
    """

    def __init__(self, path: Path, pid: int | None, command: str):
        self.path, self.pid, self.command = Path(path), pid, command
        super().__init__(f"{path} is locked by pid {pid}")


class FolderLock:
    """An advisory lock of one folder (``fcntl.flock`` on a lock file in it) that a
    writer holds while it writes there, naming itself in the file (pid and command).

    The operating system releases the lock when the holder dies, even by SIGKILL, so a
    stale lock file never keeps a folder locked. :meth:`release` removes the file while
    it still holds the lock; :meth:`acquire` checks that the file it locked is still the
    one at the path (else it was removed meanwhile and it tries again), so two writers
    never both hold it.

    Parameters
    ----------
    path : path-like
        The lock file, e.g. ``<folder>/.lock``.
    command : str
        What the holder is, written into the file for whoever is refused.
    """

    def __init__(self, path, command: str = ""):
        self.path = Path(path)
        self.command = " ".join(command.split())
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock at once or raise :class:`FolderInUse` (``OSError`` if the file
        cannot be created or locked)."""
        for _ in range(100):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                text = os.pread(fd, 4096, 0).decode("utf-8", "replace")
                os.close(fd)
                raise FolderInUse(self.path, *_holder(text)) from None
            except BaseException:
                os.close(fd)
                raise
            try:
                same = os.path.samestat(os.stat(self.path), os.fstat(fd))
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"pid {os.getpid()}\ncommand {self.command}\n".encode(), 0)
                self._fd = fd
                return self
            os.close(fd)  # released and removed by its holder while we waited: again
        raise OSError(errno.EAGAIN, "the lock file keeps being replaced", str(self.path))

    def release(self) -> None:
        """Remove the lock file and release the lock (nothing if not held)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _holder(text: str) -> tuple[int | None, str]:
    pid = re.search(r"^pid ([0-9]{1,12})$", text, re.M | re.ASCII)
    command = re.search(r"^command (.*)$", text, re.M)
    return (int(pid[1]) if pid else None), (command[1].strip() if command else "")
