"""How the command-line tools stop: Ctrl-C and SIGTERM at once with one line and the
shell's status for the signal (130 for SIGINT, 143 for SIGTERM), and the exit itself
(:func:`exit_now`).

While :func:`stop_on_signals` is active, SIGINT and SIGTERM raise
:class:`Interrupted` in the main thread. Inside an FMU's Python code the FMU glue
(:func:`turbineshell.fmu.glue.defer_signals_in_fmu`) holds the handler back until
the FMU call has returned, so an interrupt never turns into an FMI error; callers
catch :class:`Interrupted` where they can leave their files consistent.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

__all__ = ["Interrupted", "stop_on_signals", "SIGNALS", "exit_now"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """Raised by the handler of SIGINT or SIGTERM.

    A BaseException, like KeyboardInterrupt, so that ``except Exception`` does not
    swallow it.

    Attributes
    ----------
    signum : int
        The signal.
    status : int
        The exit status a shell gives a process stopped by it, 128 + signum.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.status = 128 + self.signum
        self.name = signal.Signals(self.signum).name
        super().__init__(f"interrupted by {self.name}")


def _raise(signum, frame):
    raise Interrupted(signum)


@contextlib.contextmanager
def stop_on_signals():
    """Within the block SIGINT and SIGTERM raise :class:`Interrupted`; the previous
    handlers are restored afterwards. A no-op outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, _raise)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def exit_now(status: int) -> None:
    """Leave the process with ``status`` once the output is flushed, without the
    interpreter's teardown.

    pythonfmu 0.7.0's binary corrupts the heap at exit, which can abort the process
    ("corrupted double-linked list", SIGABRT) after work that succeeded (pythonfmu
    #228). The FMI guard of the project's FMUs fixes that (docs/fmus.md, Known
    limitations); this is the second line for FMUs built without it (no C compiler), so
    that a script checking the exit status never sees a failure. Callers have written
    and closed their files before.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
