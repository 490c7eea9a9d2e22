"""Signals in a Python host of the FMUs: a handler never runs inside an FMU call.

A Python signal handler raises its exception wherever the main thread is; inside the
FMU's Python code that exception would reach pythonfmu's wrapper, which answers
fmi2Fatal. :func:`defer_signals_in_fmu` wraps the host's handlers so that inside an FMU
call (any frame of a method in :data:`FMI_ENTRY_POINTS` of a registered class) the
signal is raised again a millisecond later, until the host's own code runs. Every FMU
call is bounded (``turbineshell.fmu.glue.MAX_STEP_S``), so the host gets its signal
promptly.
"""

from __future__ import annotations

import _signal
import _thread
import signal
import threading

__all__ = ["FMI_ENTRY_POINTS", "register_entry_points", "defer_signals_in_fmu"]

#: Methods through which a host enters an FMU's Python code (pythonfmu's wrapper calls them).
FMI_ENTRY_POINTS = (
    "__init__", "setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
    "do_step", "terminate", "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string", "_get_fmu_state",
    "_set_fmu_state", "_fmu_state_to_bytes", "_fmu_state_from_bytes", "_get_log_queue",
)
_ENTRY_CODES: set = set()


def register_entry_points(cls) -> None:
    """Count ``cls``'s FMI entry points as FMU code (where signals are held back)."""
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
