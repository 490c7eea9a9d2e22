"""Session-wide pytest hooks."""

from __future__ import annotations

_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _STATUS["exit"] = int(exitstatus)


def pytest_unconfigure(config):
    """End the test process with pytest's own status once everything is reported,
    without the interpreter's teardown, which pythonfmu can abort after the suite has
    passed (see orchestration.cosim.fmi.exit_now)."""
    if "exit" in _STATUS and not hasattr(config, "workerinput"):
        from orchestration.process import exit_now

        exit_now(_STATUS["exit"])
