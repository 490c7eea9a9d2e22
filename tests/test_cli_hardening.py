"""Hardening of the command lines: one writer per results folder, a default folder per
case, leftovers of killed writes cleared, and bad output folders, bounds and requests
refused with exit 2 and one line before any simulation work.

The fail-fast cases run with ``TURBINESHELL_FMU_DIR`` pointing below ``/dev/null``: a
command that got as far as the FMU build would stop with a traceback there, so exit 2
with one line and no traceback shows the check came first.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from turbineshell.core.controller import ROBUST_DESIGN
from turbineshell.files import (
    FolderInUse,
    FolderLock,
    make_folders,
    probe_folder,
    remove_created_folders,
    remove_stale_temporaries,
    temporary_path,
)
from turbineshell.fmu.glue import MAX_STEP_S

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "orchestration" / "run.py"
#: An FMU folder that cannot exist: reaching the FMU build there is a traceback.
NO_FMUS = "/dev/null/no-fmus"
SAFE = ["--duration", "1h", "--no-progress", "--no-plots"]


def run(command, cwd, *, fail_fast=True, timeout=120) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if fail_fast:
        env["TURBINESHELL_FMU_DIR"] = NO_FMUS
    return subprocess.run([*map(str, command)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def run_py(args, cwd, **kwargs) -> subprocess.CompletedProcess:
    return run([sys.executable, SCRIPT, *args], cwd, **kwargs)


def one_error_line(proc, prog: str) -> str:
    """The single ``prog: ...`` line of a usage error (argparse's usage lines may come
    before it), after checking exit 2 and no traceback."""
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert lines, proc.stderr
    assert [line for line in lines if line.startswith(f"{prog}: ")] == [lines[-1]], lines
    assert all(line.startswith(("usage:", " ")) for line in lines[:-1]), lines
    return lines[-1]


# --------------------------------------------------------------------------- run.py rows


def _loop(tmp):
    os.symlink("loop", tmp / "loop")
    return tmp / "loop"


#: case -> (arguments given the test's folder, parts of the one error line)
BAD_RUNS = {
    "out under /proc": (lambda tmp: ["--out", "/proc/nope/x"],
                        ["--out /proc/nope/x: cannot create the folder /proc/nope",
                         os.strerror(errno.ENOENT)]),
    "out is a device": (lambda tmp: ["--out", "/dev/null"], ["/dev/null", "not a folder"]),
    "out empty": (lambda tmp: ["--out", ""], ["--out", "''", "empty"]),
    "out blank": (lambda tmp: ["--out", "  "], ["--out", "blank"]),
    "out a symlink loop": (lambda tmp: ["--out", _loop(tmp)],
                           ["--out", "loop", os.strerror(errno.ELOOP)]),
    "out through a symlink loop": (lambda tmp: ["--out", _loop(tmp) / "x"],
                                   ["--out", "loop/x", os.strerror(errno.ELOOP)]),
    "out component of 300 characters": (lambda tmp: ["--out", tmp / ("a" * 300)],
                                        ["--out", "(", "characters)",
                                         os.strerror(errno.ENAMETOOLONG)]),
    "record every beyond the steps": (lambda tmp: ["--record-every", "99999999999999999999"],
                                      ["--record-every 99999999999999999999",
                                       "60 steps", "allowed 1..60"]),
    "record every one more than the steps": (lambda tmp: ["--record-every", "61"],
                                             ["--record-every 61", "allowed 1..60"]),
    "record every of 100 digits": (lambda tmp: ["--record-every", "9" * 100],
                                   ["--record-every", "too large", "number of steps"]),
    "record every full-width digit": (lambda tmp: ["--record-every", "\uff13"],
                                      ["--record-every", "ASCII digits"]),
    "duration of 1e9 h": (lambda tmp: ["--duration", "1e9h"],
                          ["--duration", "6e+10 steps", "at most 1200000"]),
    "duration too large for a float": (lambda tmp: ["--duration", "1e400h"],
                                       ["--duration", "'1e400h'", "too large"]),
    "step above the FMUs' limit": (lambda tmp: ["--step", "2e6s", "--duration", "4e6s"],
                                   ["--step 2e+06 s", f"{MAX_STEP_S:g} s",
                                    "longest communication step"]),
    "gain in Arabic-Indic digits": (lambda tmp: ["--gain", "\u0663"], ["--gain", "ASCII"]),
    "fault zone in full-width digits": (lambda tmp: ["--fault", "stuck_on:\uff17"],
                                        ["'stuck_on:\uff17'", "ASCII digits"]),
    "contradictory faults": (lambda tmp: ["--fault", "failed:7", "--fault", "stuck_on:7"],
                             ["'failed:7'", "'stuck_on:7'", "heater of zone 7"]),
    "loss factor of 0": (lambda tmp: ["--fault", "loss_lower:0"],
                         ["'loss_lower:0'", "(0, 1000]"]),
}


@pytest.mark.parametrize("case", list(BAD_RUNS))
def test_bad_run_arguments_exit_2_with_one_line_before_any_fmu_work(case, tmp_path):
    make_args, expected = BAD_RUNS[case]
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    args = make_args(cwd)
    proc = run_py([*SAFE, "--out", tmp_path / "out", *args], cwd)
    if case.startswith(("fault", "loss")):  # the grammar follows the error line
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        line = next(x for x in proc.stderr.splitlines() if x.startswith("run.py: error:"))
    else:
        line = one_error_line(proc, "run.py")
    assert line.startswith("run.py: error: "), line
    for part in expected:
        assert part in line, f"{part!r} not in {line!r}"
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in cwd.iterdir()) == (["loop"] if "loop" in case else [])


def test_an_out_folder_too_deep_for_the_result_files_is_refused_and_removed(tmp_path):
    """The folder can be made (and locked) but its files' names would pass the system's
    path limit: the probe finds it at once, and the folders made for it are removed."""
    target = os.pathconf(tmp_path, "PC_PATH_MAX") - 16  # room for .lock, not for the CSV's
    deep = tmp_path
    while (room := target - len(str(deep)) - 1) > 0:
        deep = deep / ("b" * min(200, room))
    proc = run_py([*SAFE, "--out", deep], tmp_path)
    line = one_error_line(proc, "run.py")
    assert "cannot create files there" in line and os.strerror(errno.ENAMETOOLONG) in line
    assert "characters)" in line  # the path is shortened in the message, not echoed whole
    assert list(tmp_path.iterdir()) == []


def test_a_fault_of_100_kb_is_echoed_as_a_short_excerpt(tmp_path):
    spec = "failed:" + "7" * 100_000
    proc = run_py([*SAFE, "--out", tmp_path / "out", "--fault", spec], tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    (line,) = [x for x in proc.stderr.splitlines() if x.startswith("run.py: error:")]
    assert len(line) < 300, len(line)
    assert "... (100007 characters)" in line and "outside 1..20" in line
    assert len(proc.stderr) < 5000


# --------------------------------------------------------------------------- one writer


def _wait_for_lock(lock: Path, pid: int, proc: subprocess.Popen, seconds: float = 60.0):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if lock.is_file() and f"pid {pid}" in lock.read_text():
            return
        time.sleep(0.05)
    pytest.fail(f"{lock} never named pid {pid}")


@pytest.mark.slow
def test_a_second_run_on_a_folder_in_use_is_refused_and_sigint_releases_it(tmp_path):
    """The first run holds the folder from its start; the second is refused at once with
    exit 2 naming the first's pid; the first runs on, and its SIGINT releases the lock
    (the lock file goes, the lock can be taken) and writes nothing."""
    out = tmp_path / "case"
    out.mkdir()
    (out / "notes.txt").write_text("kept\n")
    first = subprocess.Popen([sys.executable, str(SCRIPT), "--duration", "3000h",
                              "--no-progress", "--no-plots", "--out", str(out)],
                             cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        _wait_for_lock(out / ".lock", first.pid, first)
        second = run_py(["--duration", "2h", "--no-progress", "--no-plots", "--out", out],
                        tmp_path)
        line = one_error_line(second, "run.py")
        assert line.startswith(f"run.py: error: --out {out} is in use by another run "
                               f"(pid {first.pid}, run.py --duration 3000h"), line
        assert "wait for it to finish or give another --out folder" in line
        assert first.poll() is None  # the holder was not disturbed
        first.send_signal(signal.SIGINT)
        _, stderr = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["run.py: interrupted by SIGINT; nothing was written"]
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    FolderLock(out / ".lock").acquire().release()  # free


@pytest.mark.slow
def test_a_finished_run_releases_its_folder_and_clears_dead_writers_temporaries(tmp_path):
    """Temporary files of a writer that is gone (a killed run) are removed when the next
    run takes the folder; a live process's and other files are kept; at the end the
    lock file is gone and the next run takes the folder."""
    out = tmp_path / "case"
    out.mkdir()
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    stale = [out / f".timeseries.csv.{gone.pid}.tmp", out / f".summary.json.{gone.pid}.tmp",
             out / f".probe_________.{gone.pid}.tmp"]
    for path in stale:
        path.write_text("half a file")
    live = out / f".summary.json.{os.getpid()}.tmp"  # this test's process: alive
    live.write_text("someone else's write")
    (out / "notes.txt").write_text("kept\n")
    args = ["--duration", "2h", "--no-progress", "--no-plots", "--out", out]
    proc = run_py(args, tmp_path, fail_fast=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [live.name, "notes.txt", "summary.json", "timeseries.csv"])
    FolderLock(out / ".lock").acquire().release()  # released at the end
    again = run_py(args, tmp_path, fail_fast=False, timeout=300)
    assert again.returncode == 0, again.stderr


def test_record_every_up_to_the_number_of_steps_is_taken_and_the_default_is_not_bounded():
    from orchestration.case.study import RunConfig
    from orchestration.run import build_parser

    def config(args):
        return RunConfig.from_cli(build_parser().parse_args(args), [])

    assert config(["--duration", "1h", "--record-every", "60"]).record_every == 60
    assert config(["--duration", "1h", "--record-every", "00060"]).record_every == 60
    assert config(["--duration", "5min"]).record_every == 10  # as before: 5 steps, default 10
    with pytest.raises(ValueError, match=r"--record-every 6 is more than the 5 steps .* "
                                         r"allowed 1\.\.5"):
        config(["--duration", "5min", "--record-every", "6"])


# --------------------------------------------------------------------------- folder names


def _slug(args):
    from orchestration.case.study import RunConfig
    from orchestration.run import build_parser
    from turbineshell.faults import parse_faults

    parsed = build_parser().parse_args([str(a) for a in args])
    return RunConfig.from_cli(parsed, parse_faults(parsed.fault)).slug()


@pytest.mark.parametrize("args, slug", [
    ([], "robust_full_nominal"),
    (["--fault", "stuck_on:7"], "robust_full_stuck_on-7"),  # the README's
    (["--fault", " stuck_on : 7 "], "robust_full_stuck_on-7"),
    (["--fault", "stuck_on:7", "--duration", "300h", "--step", "1min", "--gain",
      f"{ROBUST_DESIGN.proportional_K_per_mm:g}", "--hold", "300C", "--record-every", "10"],
     "robust_full_stuck_on-7"),  # the defaults
    (["--fault", "stuck_on:7", "--gain", "50"], "robust_full_stuck_on-7_gain-50"),  # paper's
    (["--controller", "paper", "--gain", "50"], "paper_full_nominal"),  # its default
    (["--duration", "48h", "--gain", "30"], "robust_full_nominal_duration-48h_gain-30"),
    (["--duration", "90min"], "robust_full_nominal_duration-90min"),
    (["--step", "30s"], "robust_full_nominal_step-30s"),
    (["--step", "0.5s", "--duration", "1h"], "robust_full_nominal_duration-1h_step-0.5s"),
    (["--hold", "310C"], "robust_full_nominal_hold-310C"),
    (["--mode", "inner", "--inner-offset", "-2.5"], "robust_inner_nominal_inner-offset--2.5K"),
    (["--no-isolation"], "robust-no-isolation_full_nominal"),
    (["--record-every", "1"], "robust_full_nominal_record-every-1"),
    (["--controller", "paper", "--fault", "failed:15,16@2h", "--gain", "0"],
     "paper_full_failed-15_16at2h_gain-0"),
])
def test_the_default_folder_names_every_setting_that_differs_from_its_default(args, slug):
    assert _slug(args) == slug


def test_a_gain_matrix_is_named_by_its_hash_and_the_default_matrix_not_at_all(tmp_path):
    def matrix(value):
        path = tmp_path / f"k{value}.csv"
        rows = [",".join(str(value if i == j else (1 if j == i + 1 else 0)) for j in range(10))
                for i in range(10)]
        path.write_text("\n".join(rows) + "\n")
        return path

    a, b = _slug(["--gain-matrix", matrix(40)]), _slug(["--gain-matrix", matrix(41)])
    assert re.fullmatch(r"robust_full_nominal_gain-matrix-[0-9a-f]{12}", a), a
    assert a != b
    k = f"{ROBUST_DESIGN.proportional_K_per_mm:g}"  # the robust design's diagonal
    diagonal = tmp_path / "k_default.csv"
    diagonal.write_text("\n".join(",".join(k if i == j else "0" for j in range(10))
                                  for i in range(10)) + "\n")
    assert _slug(["--gain-matrix", diagonal]) == "robust_full_nominal"


def test_different_cases_get_different_default_folders_and_long_names_are_bounded():
    from orchestration.case.study import MAX_SLUG_CHARS

    cases = [[], ["--duration", "48h"], ["--step", "30s"], ["--gain", "30"], ["--gain", "31"],
             ["--hold", "310C"], ["--inner-offset", "1"], ["--record-every", "5"],
             ["--no-isolation"], ["--mode", "inner"], ["--controller", "paper"]]
    slugs = [_slug(c) for c in cases]
    assert len(set(slugs)) == len(slugs), slugs
    many = [arg for z in range(1, 21) for arg in ("--fault", f"tc_drift:{z}:0.5@{z}h")]
    other = [*many[:-1], "tc_drift:20:0.25@20h"]
    long_a, long_b = _slug(many), _slug(other)
    assert len(long_a) <= MAX_SLUG_CHARS and len(long_b) <= MAX_SLUG_CHARS
    assert long_a != long_b and long_a.startswith("robust_full_tc_drift-1-0.5at1h+")


def test_run_py_uses_the_default_folder_of_its_settings(tmp_path):
    """Without --out the run claims results/<case>_<changed settings> in the checkout:
    with that folder held by this test, run.py is refused naming it."""
    args = ["--duration", "7h", "--gain", "31.25", "--record-every", "3", "--no-progress"]
    folder = REPO / "results" / "robust_full_nominal_duration-7h_gain-31.25_record-every-3"
    made = make_folders(folder)
    try:
        with FolderLock(folder / ".lock", "test"):
            proc = run_py(args, REPO)
        line = one_error_line(proc, "run.py")
        assert line.startswith(f"run.py: error: the results folder "
                               f"{folder.relative_to(REPO)} is in use by another run "
                               f"(pid {os.getpid()}, test)"), line
    finally:
        remove_created_folders(made)


# --------------------------------------------------------------------------- other commands


@pytest.mark.slow
def test_figures_refuse_an_out_that_is_not_a_folder_before_drawing(tmp_path):
    proc = run([sys.executable, "-m", "orchestration.case.figures", "--out", "/dev/null"],
               tmp_path)
    line = one_error_line(proc, "python -m orchestration.case.figures")
    assert line.endswith("error: --out /dev/null: cannot write there: "
                         f"{os.strerror(errno.ENOTDIR)}"), line


@pytest.mark.slow
@pytest.mark.parametrize("args, parts", [
    (["--free", "blanket_loss_upper_W_per_K:0:inf"],
     ["'blanket_loss_upper_W_per_K:0:inf'", "upper bound 'inf' is not a finite number",
      "NAME:LOWER:UPPER", "LOWER < UPPER"]),
    (["--free", "blanket_loss_upper_W_per_K:-inf:6"], ["lower bound '-inf'"]),
    (["--free", "blanket_loss_upper_W_per_K:\u0661:6"], ["lower bound '\u0661'"]),
    (["--name", "../x"], ["--name", "'../x'", "plain file-name stem"]),
    (["--name", "a/b"], ["'a/b'", "plain file-name stem"]),
    (["--name", ".."], ["'..'", "plain file-name stem"]),
    (["--name", ""], ["''", "plain file-name stem"]),
])
def test_calibrate_refuses_bad_bounds_and_names_with_one_line(args, parts, tmp_path):
    proc = run([sys.executable, "-m", "orchestration.analysis.calibrate", "--no-heater",
                "--out", tmp_path / "out", *args], tmp_path)
    line = one_error_line(proc, "turbineshell-calibrate")
    for part in parts:
        assert part in line, f"{part!r} not in {line!r}"
    assert "scipy" not in proc.stderr and "x0" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written, not even out


@pytest.mark.slow
def test_calibrate_refuses_an_out_it_cannot_write(tmp_path):
    proc = run([sys.executable, "-m", "orchestration.analysis.calibrate", "--no-heater",
                "--out", "/dev/null"], tmp_path)
    assert one_error_line(proc, "turbineshell-calibrate") == (
        f"turbineshell-calibrate: --out /dev/null: {os.strerror(errno.ENOTDIR)}")


# --------------------------------------------------------------------------- the helpers


def test_folder_lock_refuses_a_second_holder_naming_the_first_and_is_released(tmp_path):
    path = tmp_path / ".lock"
    first = FolderLock(path, "run.py --duration\n2h").acquire()
    assert path.read_text() == f"pid {os.getpid()}\ncommand run.py --duration 2h\n"
    with pytest.raises(FolderInUse) as busy:
        FolderLock(path, "second").acquire()
    assert (busy.value.pid, busy.value.command) == (os.getpid(), "run.py --duration 2h")
    first.release()
    assert not path.exists()
    with FolderLock(path, "third"):
        assert "command third" in path.read_text()
    assert not path.exists()


def test_a_lock_of_a_killed_holder_is_free_at_once(tmp_path):
    """SIGKILL leaves the lock file behind but not the lock: the next writer takes it."""
    path = tmp_path / ".lock"
    code = ("import sys, time; from turbineshell.files import FolderLock; "
            f"FolderLock({str(path)!r}, 'holder').acquire(); print('held', flush=True); "
            "time.sleep(600)")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(FolderInUse) as busy:
            FolderLock(path).acquire()
        assert busy.value.pid == holder.pid
    finally:
        holder.kill()
        holder.wait()
    assert path.exists()  # stale file, free lock
    with FolderLock(path, "next"):
        assert f"pid {os.getpid()}" in path.read_text()


def test_stale_temporaries_of_dead_writers_only_are_removed(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    dead = temporary_path(tmp_path / "timeseries.csv", gone.pid)
    alive = temporary_path(tmp_path / "summary.json")
    never = tmp_path / ".x.0.tmp"  # pid 0 is no writer
    keep = [alive, tmp_path / "timeseries.csv", tmp_path / ".lock", tmp_path / "a.tmp"]
    for path in [dead, never, *keep]:
        path.write_text("x")
    (tmp_path / f".sub.{gone.pid}.tmp").mkdir()  # not a file: kept
    assert sorted(remove_stale_temporaries(tmp_path)) == sorted([dead, never])
    assert all(p.exists() for p in keep)


def test_make_folders_reports_what_it_made_and_undoes_it_on_failure(tmp_path):
    made = make_folders(tmp_path / "a" / "b" / "c")
    assert made == [tmp_path / "a", tmp_path / "a" / "b", tmp_path / "a" / "b" / "c"]
    assert make_folders(tmp_path / "a" / "b") == []
    (tmp_path / "a" / "b" / "c" / "f").write_text("x")
    remove_created_folders(made)  # c holds a file: it and those above it stay
    assert (tmp_path / "a" / "b" / "c" / "f").exists()
    shutil.rmtree(tmp_path / "a")
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError):
        make_folders(tmp_path / "file" / "x")
    with pytest.raises(OSError) as err:
        make_folders(tmp_path / "new" / ("a" * 300))
    assert err.value.errno == errno.ENAMETOOLONG
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # "new" undone


def test_probe_folder_leaves_nothing_and_fails_on_a_name_past_the_limit(tmp_path):
    probe_folder(tmp_path, ".timeseries.csv.1234567.tmp")
    assert list(tmp_path.iterdir()) == []
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    with pytest.raises(OSError) as err:
        probe_folder(tmp_path, "x" * (name_max + 1))
    assert err.value.errno == errno.ENAMETOOLONG
