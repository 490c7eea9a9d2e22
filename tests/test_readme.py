"""The README's quick start, run as written: ``python orchestration/run.py --fault stuck_on:7``
prints the block the README shows after "It prints:" (issue 22).

Only ``--no-progress`` and ``--out`` are added (no progress bar on stderr; the results go
to a temporary folder), so every printed line but the results folder must equal the
README's exactly. The run builds the FMUs if they are stale and co-simulates 300 h
through them: slow (the check of the README's own text is not).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
COMMAND = "python orchestration/run.py --fault stuck_on:7"
RESULTS_LINE = "  results               : "


def readme_block() -> tuple[str, list[str]]:
    """The quick-start command line of the README and the code block after "It prints:"."""
    text = README.read_text(encoding="utf-8")
    quick_start = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    command = re.search(r"&& (python orchestration/run\.py [^\n]*)", quick_start)
    assert command, "the quick start no longer runs orchestration/run.py"
    printed = re.search(r"It prints:\n\n```\n(.*?)\n```", quick_start, re.S)
    assert printed, "no code block after 'It prints:' in the README's quick start"
    return command.group(1).strip(), printed.group(1).splitlines()


def test_the_readme_block_is_the_run_py_summary():
    command, block = readme_block()
    assert command == COMMAND
    assert block[0].startswith("case: ") and block[-1].startswith(RESULTS_LINE), block


@pytest.mark.slow
def test_quick_start_prints_the_readme_block(tmp_path):
    _, block = readme_block()
    out = tmp_path / "quick_start"
    argv = COMMAND.split()[1:] + ["--no-progress", "--out", str(out)]
    proc = subprocess.run([sys.executable, *argv], cwd=REPO, capture_output=True, text=True,
                          timeout=1800)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith("case: ")]
    assert len(starts) == 1, proc.stdout
    printed = lines[starts[0]:starts[0] + len(block)]
    assert len(printed) == len(block), proc.stdout
    assert printed[:-1] == block[:-1]
    assert printed[-1].startswith(RESULTS_LINE) and printed[-1].endswith(out.name), printed[-1]
    assert (out / "summary.json").is_file()
