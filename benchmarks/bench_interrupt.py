"""Seconds from a signal to the end of ``run.py`` and ``campaign.py`` (issue 13: <= 1 s).

Each try starts the command, waits until it is busy (``run.py``: 4 s into a 3000 h
co-simulation; ``campaign.py``: its first chunk stored, the second one running), sends
SIGINT or SIGTERM and times the process's end; it also checks the exit status (130 or
143) and that stderr is one line.

    python benchmarks/bench_interrupt.py [--tries 5] [--json docs/benchmarks/interrupt.json]

``--json`` keeps the figures (the pages quote them from that file:
``python -m orchestration.case.docs_numbers``).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from orchestration.campaign import stored_chunks
from orchestration.interop.fmus import ensure_built

REPO = Path(__file__).resolve().parents[1]
CAMPAIGN = """
[campaign]
name = "bench-interrupt"
seed = 5
draws = 4
duration_h = 20
step_s = 60

[[row]]
name = "1 failed"
kind = "failed"
k = 1
"""


def one_try(command, signum, ready) -> tuple[float, int, list[str]]:
    proc = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    while not ready() and proc.poll() is None:
        time.sleep(0.01)
    sent = time.perf_counter()
    proc.send_signal(signum)
    proc.wait()
    seconds = time.perf_counter() - sent
    return seconds, proc.returncode, proc.stderr.read().strip().splitlines()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tries", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="also write the figures to FILE")
    args = parser.parse_args()
    figures: dict[str, dict] = {}
    ensure_built()
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "c.toml"
        toml.write_text(CAMPAIGN)
        for signum in (signal.SIGINT, signal.SIGTERM):
            cases = {}
            for k in range(args.tries):
                out = Path(tmp) / f"run-{signum}-{k}"
                t0 = time.perf_counter()
                cases.setdefault("run.py", []).append(one_try(
                    [sys.executable, "orchestration/run.py", "--fault", "stuck_on:7",
                     "--duration", "3000h", "--no-progress", "--out", str(out)], signum,
                    lambda t0=t0: time.perf_counter() - t0 > 4.0))
                db = Path(tmp) / f"camp-{signum}-{k}" / "campaign.sqlite"
                cases.setdefault("campaign.py", []).append(one_try(
                    [sys.executable, "-m", "orchestration.campaign", "run", str(toml), "--out",
                     str(db.parent), "--chunk-size", "40", "--no-progress", "--no-report"],
                    signum, lambda db=db: len(stored_chunks(db)) >= 1))
            for name, tries in cases.items():
                seconds = np.array([t[0] for t in tries])
                statuses = sorted({t[1] for t in tries})
                one_line = all(len(t[2]) == 1 for t in tries)
                figures.setdefault(name, {})[signal.Signals(signum).name] = {
                    "tries": len(tries), "median_s": float(np.median(seconds)),
                    "max_s": float(seconds.max()), "exit_statuses": statuses,
                    "one_line_on_stderr": one_line}
                print(f"{name:12s} {signal.Signals(signum).name}: {len(tries)} tries, "
                      f"median {np.median(seconds):.3f} s, max {seconds.max():.3f} s, "
                      f"exit {statuses}, one line on stderr: {one_line}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        figures["command"] = f"python benchmarks/bench_interrupt.py --tries {args.tries}"
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
