"""Every FMU call is bounded (issue 21): a long communication step is refused, and a
signal sent while a host steps at the longest allowed step ends the host promptly.

Before: after one 1e9 s step the controller's next doStep took 69 s (the observer
predicted once per elapsed 60 s sample), and SIGINT could not end it (the deferred
signal is re-raised every millisecond for as long as the FMU call lasts).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from orchestration.interop.fmus import ensure_built
from turbineshell.fmu.glue import MAX_STEP_S

#: Every test here builds and loads the FMUs.
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
ERROR, DISCARD = 3, 2

HOST = textwrap.dedent("""
    import json, os, sys, time
    from fmpy.fmi1 import FMICallException
    from orchestration.cosim.fmi import FmuInstance

    path, name, max_step = sys.argv[1], sys.argv[2], float(sys.argv[3])
    inst = FmuInstance(path, "long-" + name)
    inst.initialize(0.0, None, None)
    try:
        inst.fmu.doStep(0.0, 10.0 * max_step)
        refused = None
    except FMICallException as err:
        refused = err.status
    message = inst.messages[-1] if inst.messages else ""
    print(json.dumps({"refused": refused, "message": message}), flush=True)
    t, longest = 0.0, 0.0
    try:
        while True:
            start = time.perf_counter()
            inst.fmu.doStep(t, max_step)  # the longest step there is, for ever
            longest = max(longest, time.perf_counter() - start)
            t += max_step
            if t == max_step:
                print("stepping", flush=True)
    except KeyboardInterrupt:
        print(json.dumps({"longest_call_s": longest, "steps": t / max_step}), flush=True)
        os._exit(130)
""")


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.mark.parametrize("name", ["plant", "controller", "deflection"])
def test_a_step_longer_than_the_maximum_is_refused_and_sigint_ends_the_host(fmus, name,
                                                                          tmp_path):
    script = tmp_path / "host.py"
    script.write_text(HOST)
    proc = subprocess.Popen([sys.executable, str(script), str(fmus[name]), name,
                             repr(MAX_STEP_S)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        first = json.loads(proc.stdout.readline())
        assert first["refused"] == ERROR, first  # from the guard, the instance unchanged
        assert f"{10 * MAX_STEP_S:.15g}" in first["message"]
        assert f"{MAX_STEP_S:.15g}" in first["message"]
        assert proc.stdout.readline().strip() == "stepping"
        time.sleep(0.5)  # a few maximal steps: the observer predicts 16,667 periods each
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
        after = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    last = json.loads(stdout.strip().splitlines()[-1])
    assert last["steps"] >= 1
    # reported, not asserted on (timing belongs to benchmarks/bench_interrupt.py)
    print(f"{name}: longest maximal step {last['longest_call_s']:.3f} s, "
          f"SIGINT to exit {after:.3f} s")
