"""Session-wide pytest hooks, and the guard that keeps the fast selection free of FMUs.

``python -m pytest -m "not slow"`` must run without building or loading an FMU. Every
test not marked ``slow`` runs (setup, call and teardown) with

- ``TURBINESHELL_FMU_DIR`` pointing at an empty folder of the session's, which must
  still be empty afterwards (catches a subprocess, e.g. ``run.py``, that builds);
- :func:`orchestration.interop.fmus.ensure_built` and ``is_current`` (through the
  bundle staging they both start with) and fmpy's FMU loading (``fmpy.fmi1._FMU``,
  the base of ``FMU2Slave``) refused with an error naming the test.

A test that trips the guard fails with "mark it slow".
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest

_STATUS = {}
_GUARD_DIR: list[Path] = []
_FMU_ENV = "TURBINESHELL_FMU_DIR"


class FmuUseInFastTest(RuntimeError):
    """An FMU was built or loaded by a test not marked ``slow``."""


def _guard_dir() -> Path:
    if not _GUARD_DIR:
        _GUARD_DIR.append(Path(tempfile.mkdtemp(prefix="turbineshell_no_fmus_")))
    return _GUARD_DIR[0]


@contextmanager
def _no_fmus(item, used: list[str]):
    """Refuse FMU builds and loads while a non-slow test's phase runs."""
    import fmpy.fmi1

    import orchestration.interop.fmus as fmus

    def refuse(what):
        def refused(*args, **kwargs):
            used.append(what)
            raise FmuUseInFastTest(
                f"{item.nodeid} {what} but is not marked slow: mark it slow "
                "(pytest.mark.slow), see tests/conftest.py")
        return refused

    saved_env = os.environ.get(_FMU_ENV)
    saved = (fmus.stage_bundle, fmpy.fmi1._FMU.__init__)
    os.environ[_FMU_ENV] = str(_guard_dir())
    fmus.stage_bundle = refuse("builds or checks the FMUs (ensure_built / is_current)")
    fmpy.fmi1._FMU.__init__ = refuse("loads an FMU with fmpy")
    try:
        yield
    finally:
        fmus.stage_bundle, fmpy.fmi1._FMU.__init__ = saved
        if saved_env is None:
            os.environ.pop(_FMU_ENV, None)
        else:
            os.environ[_FMU_ENV] = saved_env


def _emptied(folder: Path) -> list[str]:
    """Empty ``folder``; return the names that were in it."""
    left = sorted(p.name for p in folder.iterdir())
    for path in folder.iterdir():
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    return left


def _guarded_phase(item):
    if item.get_closest_marker("slow") is not None:
        return (yield)
    used: list[str] = []
    try:
        with _no_fmus(item, used):
            result = yield
    finally:
        left = _emptied(_guard_dir())
    if left:
        pytest.fail(f"{item.nodeid} wrote {left} into $TURBINESHELL_FMU_DIR (a subprocess "
                    "built FMUs) but is not marked slow: mark it slow", pytrace=False)
    if used:  # raised inside the test, even if the test caught it
        pytest.fail(f"{item.nodeid} {used[0]} but is not marked slow: mark it slow",
                    pytrace=False)
    return result


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    return (yield from _guarded_phase(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    return (yield from _guarded_phase(item))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    return (yield from _guarded_phase(item))


def pytest_sessionfinish(session, exitstatus):
    _STATUS["exit"] = int(exitstatus)
    for path in _GUARD_DIR:
        shutil.rmtree(path, ignore_errors=True)


def pytest_unconfigure(config):
    """End the test process with pytest's own status once everything is reported,
    without the interpreter's teardown, which pythonfmu can abort after the suite has
    passed (see orchestration.cosim.fmi.exit_now)."""
    if "exit" in _STATUS and not hasattr(config, "workerinput"):
        from orchestration.process import exit_now

        exit_now(_STATUS["exit"])
