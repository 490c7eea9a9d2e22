"""The command line, through the real entry points: run.py as a script and turbineshell-run."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from turbineshell.faults import FAULT_KINDS

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "orchestration" / "run.py"
CONSOLE_SCRIPT = Path(sys.executable).parent / "turbineshell-run"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Prepended to every bad-argument case, so a case that wrongly succeeds stays short and
# writes nowhere in the repository; a later (bad) value of the same option wins.
SAFE = ["--duration", "1h", "--no-progress", "--no-plots"]


def run_cli(args, cwd, *, command=None, timeout=300) -> subprocess.CompletedProcess:
    command = command or [sys.executable, str(SCRIPT)]
    return subprocess.run([*command, *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def assert_no_traceback(proc):
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stdout, proc.stdout


def read_csv(path: Path) -> tuple[list[str], list[dict[str, float]]]:
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [dict(zip(header, map(float, row), strict=True)) for row in reader]
    return header, rows


# --------------------------------------------------------------------------- help


def test_help_shows_fault_grammar_and_exit_statuses(tmp_path):
    proc = run_cli(["--help"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for kind in FAULT_KINDS.values():
        assert kind.name in out
        assert kind.usage in out
    assert "stuck_on:Z" in out and "@ONSET" in out
    assert "exit status" in out
    status = out[out.index("exit status"):]
    for code, word in [(0, "done"), (2, "bad"), (3, "build"), (4, "co-simulation"),
                       (130, "interrupted")]:
        assert f"{code} " in status and word in status
    for option in ("--fault", "--duration", "--step", "--mode", "--gain", "--gain-matrix",
                   "--hold", "--out", "--no-plots", "--no-progress"):
        assert option in out
    assert_no_traceback(proc)


def test_console_script_help(tmp_path):
    if not CONSOLE_SCRIPT.is_file():
        pytest.skip(f"{CONSOLE_SCRIPT} not installed")
    proc = run_cli(["--help"], tmp_path, command=[str(CONSOLE_SCRIPT)])
    assert proc.returncode == 0, proc.stderr
    assert all(name in proc.stdout for name in FAULT_KINDS)
    assert "exit status" in proc.stdout
    assert_no_traceback(proc)


def test_console_script_usage_error_exits_2(tmp_path):
    if not CONSOLE_SCRIPT.is_file():
        pytest.skip(f"{CONSOLE_SCRIPT} not installed")
    proc = run_cli([*SAFE, "--out", tmp_path / "out", "--fault", "bogus:1"], tmp_path,
                   command=[str(CONSOLE_SCRIPT)])
    assert proc.returncode == 2
    assert "'bogus'" in proc.stderr
    assert_no_traceback(proc)


# --------------------------------------------------------------------------- bad arguments

BAD_ARGUMENTS = {
    "fault zone 21": (["--fault", "stuck_on:21"], ["zone 21", "1..20", "stuck_on:Z"]),
    "fault unknown kind": (["--fault", "bogus:1"], ["'bogus'", "stuck_on:Z", *FAULT_KINDS]),
    "fault onset no unit": (["--fault", "failed:3@5"], ["'5'", "stuck_on:Z"]),
    "fault factor range": (["--fault", "airgap:3:1e9"], ["1e9", "allowed range"]),
    "fault takes no factor": (["--fault", "failed:3:2"], ["no factor", "failed:Z"]),
    # '@' with no time after it must not silently mean "from t = 0" (currently runs: bug).
    "fault empty onset": (["--fault", "failed:7@"], ["'failed:7@'", "onset"]),
    "faults in conflict": (["--fault", "failed:7", "--fault", "failed:7@10h"],
                           ["heater_failed_7", "'failed:7'", "'failed:7@10h'"]),
    "duration no unit": (["--duration", "10"], ["--duration", "'10'", "s, min, h or d"]),
    # argparse takes '-5h' for an option and says only "expected one argument" (bug).
    "duration negative": (["--duration", "-5h"], ["--duration", "-5h"]),
    "duration negative =": (["--duration=-5h"], ["--duration", "'-5h'"]),
    "duration zero": (["--duration", "0h"], ["--duration", "'0h'", "positive"]),
    "duration not whole steps": (["--duration", "90s"], ["--duration", "90", "--step", "60"]),
    "step not a time": (["--step", "abc"], ["--step", "'abc'", "s, min, h or d"]),
    "step not dividing sample": (["--step", "7s"], ["--step", "7", "60"]),
    "hold unit": (["--hold", "300F"], ["--hold", "'300F'", "C or K"]),
    "hold below range": (["--hold", "20C"], ["293.15", "allowed range"]),
    "mode": (["--mode", "wrong"], ["--mode", "'wrong'", "full", "inner", "off"]),
    "gain nan": (["--gain", "nan"], ["--gain", "'nan'", "finite"]),
    "gain not a number": (["--gain", "abc"], ["--gain", "'abc'"]),
    "gain and gain matrix": (["--gain", "5", "--gain-matrix", "somefile"],
                             ["--gain ", "--gain-matrix"]),
    "gain matrix missing": (["--gain-matrix", "missing.csv"], ["--gain-matrix", "missing.csv"]),
    "record every 0": (["--record-every", "0"], ["--record-every", "'0'", ">= 1"]),
    "unknown option": (["--bogus"], ["--bogus"]),
    "controller": (["--controller", "pid"], ["--controller", "'pid'", "robust", "paper"]),
    "gain negative": (["--gain", "-5"], ["--gain -5", "negative", ">= 0"]),
    "too many steps": (["--step", "1s", "--duration", "1000d"],
                       ["--duration", "8.64e+07 steps", "at most 1200000"]),
    "noise negative": (["--noise=-0.1"], ["--noise", "sigma_K = -0.1", "[0, 10]"]),
    "resolution too coarse": (["--resolution", "20"],
                              ["--resolution", "resolution_K = 20.0", "[0, 10]"]),
    "seed not whole": (["--seed", "1.5"], ["--seed", "'1.5'", "0..2**63-1"]),
    "blanket fault kind": (["--fault", "btc_bias:7"], ["'btc_bias:7'", "KELVIN"]),
}


@pytest.mark.parametrize("case", list(BAD_ARGUMENTS))
def test_bad_argument_exits_2_naming_it_without_traceback(case, tmp_path):
    args, expected = BAD_ARGUMENTS[case]
    proc = run_cli([*SAFE, "--out", tmp_path / "out", *args], tmp_path)
    assert_no_traceback(proc)
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert proc.stderr.startswith("usage:")
    for part in expected:
        assert part in proc.stderr, f"{part!r} not in {proc.stderr!r}"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("rows", [3, 11])
def test_gain_matrix_of_wrong_shape_exits_2(rows, tmp_path):
    path = tmp_path / "gain.csv"
    path.write_text("\n".join(",".join(["50"] * rows) for _ in range(rows)) + "\n")
    proc = run_cli([*SAFE, "--out", tmp_path / "out", "--gain-matrix", path], tmp_path)
    assert_no_traceback(proc)
    assert proc.returncode == 2
    assert str(path) in proc.stderr
    assert "10 x 10" in proc.stderr and f"({rows}, {rows})" in proc.stderr


def test_gain_matrix_not_numbers_exits_2(tmp_path):
    path = tmp_path / "gain.csv"
    path.write_text("a,b\nc,d\n")
    proc = run_cli([*SAFE, "--out", tmp_path / "out", "--gain-matrix", path], tmp_path)
    assert_no_traceback(proc)
    assert proc.returncode == 2
    assert str(path) in proc.stderr


@pytest.mark.parametrize("step, seconds", [
    ("0.1s", 0.1), ("0.2s", 0.2), ("0.3s", 0.3), ("0.5s", 0.5), ("1.5s", 1.5), ("30s", 30.0),
    ("1min", 60.0),
])
def test_step_dividing_the_sample_period_is_accepted(step, seconds):
    """Every step that divides the 60 s controller period is accepted (0.1 s: bug)."""
    from orchestration.case.study import RunConfig
    from orchestration.run import build_parser

    args = build_parser().parse_args(["--step", step, "--duration", "1h"])
    config = RunConfig.from_cli(args, [])
    assert config.dt_s == pytest.approx(seconds)


# --------------------------------------------------------------------------- real runs


@pytest.fixture(scope="module")
def stuck_on_run(tmp_path_factory):
    """The brief's case: relay 7 stuck closed from 1 h, 3 h in all, default recording."""
    cwd = tmp_path_factory.mktemp("cwd")
    out = tmp_path_factory.mktemp("stuck_on") / "out"
    proc = run_cli(["--fault", "stuck_on:7@1h", "--duration", "3h", "--no-progress",
                    "--out", out], cwd)
    return proc, out, cwd


@pytest.mark.slow
def test_run_exits_0_and_prints_summary(stuck_on_run):
    proc, out, cwd = stuck_on_run
    assert proc.returncode == 0, proc.stderr
    assert_no_traceback(proc)
    assert "peak-to-peak" in proc.stdout
    assert "stuck_on:7@1h" in proc.stdout
    assert str(out) in proc.stdout
    assert not (cwd / "results").exists()  # --out honoured: nothing beside it


@pytest.mark.slow
def test_run_writes_timeseries(stuck_on_run):
    proc, out, _ = stuck_on_run
    assert proc.returncode == 0, proc.stderr
    header, rows = read_csv(out / "timeseries.csv")
    assert header[0] == "time_s"
    for name in ("heater_cmd_7", "heater_input_7", "isolate_7", "y_mid_m", "T_zone_7_K",
                 "E_heater_J"):
        assert name in header
    times = [r["time_s"] for r in rows]
    assert times[0] == 0.0
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    assert times[-1] == 10800.0
    after = [r for r in rows if r["time_s"] >= 3600.0]
    before = [r for r in rows if r["time_s"] < 3600.0]
    assert after and before
    assert all(r["heater_input_7"] == 1 for r in after)
    assert all(r["heater_input_7"] == r["heater_cmd_7"] for r in before)
    # the controller is not told: its own command is not forced on
    assert any(r["heater_cmd_7"] == 0 for r in after)
    # it finds out from the power feedback and opens zone 7's contactor: no power after
    isolated = [r for r in after if r["isolate_7"] == 1]
    assert isolated and all(r["P_heater_7_W"] == 0.0 for r in isolated[1:])
    assert all(r["isolate_7"] == 0 for r in before)
    for z in range(1, 21):  # no other zone is touched
        if z != 7:
            assert all(r[f"heater_input_{z}"] == r[f"heater_cmd_{z}"] for r in rows)


@pytest.mark.slow
def test_run_writes_summary_json(stuck_on_run):
    proc, out, _ = stuck_on_run
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    metrics = summary["metrics"]
    for key in ("peak_to_peak_pct", "reduction_vs_uncontrolled_pct", "heater_energy_kWh"):
        assert isinstance(metrics[key], float)
    assert metrics["peak_to_peak_pct"] > 0.0
    assert metrics["heater_energy_kWh"] > 0.0  # relay 7 at least is on for 2 h
    assert isinstance(metrics["relay_operations_total"], int)
    assert metrics["relay_operations_total"] >= 0
    assert "time_to_hold_h" in metrics
    assert metrics["time_to_hold_h"] is None or isinstance(metrics["time_to_hold_h"], float)
    assert summary["config"]["faults"] == ["stuck_on:7@1h"]
    assert summary["config"]["duration_h"] == 3.0
    assert summary["config"]["mode"] == "full"
    assert summary["config"]["controller"] == "robust"  # the default
    # the relay stuck closed from 1 h is found from its power feedback and isolated
    (found,) = metrics["detected_faults"]
    assert (found["zone"], found["kind"], found["isolated"]) == (7, "stuck closed", True)
    assert 1.0 < found["detected_h"] < 3.0
    assert "zone 7 stuck closed at" in proc.stdout


@pytest.mark.slow
def test_run_writes_png_figures(stuck_on_run):
    proc, out, _ = stuck_on_run
    assert proc.returncode == 0, proc.stderr
    for name in ("profiles.png", "midspan.png"):
        data = (out / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE), name
        assert len(data) > 1000, name


@pytest.mark.slow
def test_no_plots_and_exact_onset_step(tmp_path):
    """--no-plots writes no PNG; with every step recorded the override starts at 3600 s."""
    out = tmp_path / "out"
    proc = run_cli(["--fault", "stuck_on:7@1h", "--duration", "2h", "--no-progress",
                    "--no-plots", "--record-every", "1", "--out", out], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert_no_traceback(proc)
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "timeseries.csv"]
    _, rows = read_csv(out / "timeseries.csv")
    assert [r["time_s"] for r in rows] == [60.0 * k for k in range(121)]
    by_time = {r["time_s"]: r for r in rows}
    assert by_time[3540.0]["heater_input_7"] == by_time[3540.0]["heater_cmd_7"]
    assert all(r["heater_input_7"] == 1 for r in rows if r["time_s"] >= 3600.0)


def test_unwritable_out_is_refused_before_any_simulation(tmp_path):
    """--out under a read-only folder: exit 2 naming it, at once (no FMU build, no run)."""
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        proc = run_cli([*SAFE, "--out", locked / "sub" / "out"], tmp_path, timeout=60)
        assert proc.returncode == 2
        assert f"{locked} is not a writable folder" in proc.stderr
        assert_no_traceback(proc)
    finally:
        locked.chmod(0o700)


def test_unwritable_out_check_names_the_folder(tmp_path, monkeypatch):
    """The same check in process, for a user who can write anywhere: os.access says no."""
    from orchestration.case.study import check_writable_folder

    monkeypatch.setattr("orchestration.case.folders.os.access", lambda path, mode: False)
    with pytest.raises(ValueError, match=f"{tmp_path} is not a writable folder"):
        check_writable_folder(tmp_path / "a" / "b")


@pytest.mark.slow
def test_out_that_is_a_file_exits_non_zero_without_traceback(tmp_path):
    """--out naming an existing file: a clear error, not a FileExistsError traceback (bug)."""
    target = tmp_path / "not_a_dir"
    target.write_text("x")
    proc = run_cli([*SAFE, "--out", target], tmp_path)
    assert proc.returncode != 0
    assert_no_traceback(proc)
    assert str(target) in proc.stderr


def test_figures_command_draws_every_figure_by_default_and_names_a_bad_one(
        monkeypatch, tmp_path, capsys):
    """`python -m orchestration.case.figures` with no name draws all three (the
    documented default; Python 3.11's argparse refused it with `choices`), a name
    draws that one, and an unknown name is a usage error listing the valid ones."""
    from orchestration.case import figures

    drawn = []
    monkeypatch.setattr(figures, "FIGURES", {
        name: (lambda out, name=name: drawn.append((name, out)) or out / f"{name}.png")
        for name in figures.FIGURES})
    assert figures.main(["--out", str(tmp_path)]) == 0
    assert drawn == [(name, tmp_path) for name in ("fig2", "fig5", "fig6")]
    drawn.clear()
    assert figures.main(["fig6", "--out", str(tmp_path)]) == 0
    assert drawn == [("fig6", tmp_path)]
    with pytest.raises(SystemExit) as err:
        figures.main(["fig9"])
    assert err.value.code == 2
    assert "unknown figure 'fig9': valid figures are fig2, fig5, fig6" in capsys.readouterr().err
