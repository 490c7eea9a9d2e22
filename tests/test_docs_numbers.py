"""The numbers the README and the docs quote come from the committed result files
(issue 22): the generated blocks equal what the campaign tables and the benchmarks'
kept figures (docs/benchmarks/*.json) give, and the check fails when a file changes.
Nothing here builds an FMU or runs a benchmark: the kept files are only read."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from orchestration.case import bench_numbers as bn
from orchestration.case import docs_numbers as dn

BENCH_BLOCKS = ("closed-loop-benchmarks", "campaign-benchmarks")
MACHINE = {"cpu", "cores", "load_average_1min", "python", "numpy", "numba", "date", "commit",
           "changed_files", "command", "others_cpu_pct", "steal_pct"}
CLOSED_LOOP = {"controller", "hours", "dt_s", "steps", "repeats", "runs_s", "best_s",
               "median_s", "us_per_step", "in_process_s"}
CAMPAIGN = {"controller", "scheduler", "workers", "chunk_size", "scenarios", "hours", "dt_s",
            "elapsed_s", "cooldowns_per_s", "peak_rss_self_mb", "peak_rss_children_mb",
            "batch_flop", "batch_gflop_per_s", "matmul_gflop_per_s", "flop_at_matmul_rate_s",
            "fmu_run_s", "fmu_all_scenarios_s", "speedup_over_fmus", "flop_per_scenario_step",
            "efficiency", "matmul_as_set_gflop_per_s", "matmul_blas", "matmul_unset"}


def test_the_pages_equal_what_the_result_files_give():
    proc = subprocess.run([sys.executable, "-m", "orchestration.case.docs_numbers",
                           "--check"], cwd=dn.REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == dn.EXIT_OK, proc.stderr


def test_every_block_is_on_a_page_and_a_changed_table_changes_its_block():
    made = {name: make() for name, make in dn.blocks().items()}
    text = "\n".join(page.read_text() for page in dn.PAGES)
    for name in made:
        assert f"<!-- numbers:{name} -->" in text, name
    paper, robust, no_contactors = (dn.read_table(dn.CAMPAIGN / f"table1-{c}.csv")
                                    for c in ("paper", "robust", "robust-no-isolation"))
    robust["2 air gaps"] = robust["2 air gaps"] | {"worst_pct": "13.96"}
    changed = dn.table1_readme(paper, robust, no_contactors)
    assert changed != made["table1-readme"]
    assert "| 2 air gaps | 14 | 30.3 | **14.0** |" in changed  # at or below: bold
    page = dn.REPO / "README.md"
    assert dn.regenerate(page.read_text(), {"table1-readme": changed}) != page.read_text()


def test_the_sensor_sentence_is_computed_from_the_rows():
    paper, robust = (dn.read_table(dn.CAMPAIGN / "sensors" / f"table1-{c}.csv")
                     for c in ("paper", "robust"))
    nominal = float(robust["nominal"]["worst_pct"])
    single = max(float(robust[r]["worst_pct"]) for k in dn.ABRUPT_SINGLE
                 for r in dn.SENSOR_KINDS[k][0])
    text = dn.sensors_readme(paper, robust)
    assert f"at most {single - nominal:.1f} points" in text
    assert f"({nominal:.1f} %," in text


def _kept(bench: str) -> dict[str, dict]:
    return {c: bn.read_figures(dn.BENCHMARKS / bn.FILES[bench, c]) for c in ("robust", "paper")}


def test_the_benchmark_blocks_on_the_page_equal_what_the_kept_files_give():
    made = dn.blocks()
    page = (dn.REPO / "docs" / "benchmarks.md").read_text()
    for name in BENCH_BLOCKS:
        found = dn._marked(name).search(page)
        assert found, name
        assert found[2] == made[name](), f"{name}: run python -m orchestration.case.docs_numbers"


@pytest.mark.parametrize("bench, fields", [("closed_loop", CLOSED_LOOP), ("campaign", CAMPAIGN)])
def test_each_kept_file_holds_its_figures_the_machine_and_its_own_command(bench, fields):
    for controller, figures in _kept(bench).items():
        name = bn.FILES[bench, controller]
        assert figures["benchmark"] == bench and figures["controller"] == controller, name
        assert fields <= set(figures), (name, sorted(fields - set(figures)))
        assert MACHINE <= set(figures["machine"]), (name, sorted(MACHINE - set(figures["machine"])))
        command = figures["machine"]["command"]
        assert command.startswith(f"python benchmarks/bench_{bench}.py "), command
        # one controller to its file, or both in one run to the folder
        both = "--controller both" in command and command.endswith("--json docs/benchmarks")
        assert both or (f"--controller {controller}" in command
                        and f"docs/benchmarks/{name}" in command), command
        assert all(math.isfinite(v) and v > 0 for k, v in figures.items()
                   if k.endswith("_s") and k != "runs_s"), name


def test_the_closed_loop_figures_agree_with_each_other():
    for figures in _kept("closed_loop").values():
        runs = figures["runs_s"]
        assert len(runs) == figures["repeats"] and figures["best_s"] == min(runs)
        assert min(runs) <= figures["median_s"] <= max(runs)
        assert math.isclose(figures["us_per_step"], 1e6 * min(runs) / figures["steps"])
        assert figures["steps"] == round(figures["hours"] * 3600 / figures["dt_s"])


def test_the_campaign_figures_agree_with_each_other():
    for figures in _kept("campaign").values():
        rate = figures["scenarios"] / figures["elapsed_s"]
        assert math.isclose(figures["cooldowns_per_s"], rate)
        assert math.isclose(figures["speedup_over_fmus"],
                            figures["fmu_all_scenarios_s"] / figures["elapsed_s"])
        assert math.isclose(figures["fmu_all_scenarios_s"],
                            figures["scenarios"] * figures["fmu_run_s"])


def test_a_changed_figure_changes_its_block():
    loop = _kept("closed_loop")
    slower = loop["paper"] | {"best_s": loop["paper"]["best_s"] + 1.0}
    text = bn.closed_loop_block(loop["robust"], slower)
    assert text != bn.closed_loop_block(loop["robust"], loop["paper"])
    assert f"| `paper` | {slower['best_s']:.2f} s |" in text
    camp = _kept("campaign")
    faster = camp["robust"] | {"cooldowns_per_s": 999.0}
    text = bn.campaign_block(faster, camp["paper"])
    assert "**999**" in text and text != bn.campaign_block(camp["robust"], camp["paper"])
    page = dn.REPO / "docs" / "benchmarks.md"
    assert dn.regenerate(page.read_text(), {"campaign-benchmarks": text}) != page.read_text()


def test_a_missing_kept_file_stops_the_generator_with_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        bn.blocks(tmp_path)["campaign-benchmarks"]()
    assert stop.value.code == dn.EXIT_USAGE
    assert "campaign_robust.json" in capsys.readouterr().err


def test_the_kept_file_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    path = tmp_path / "figures.json"
    run = bn.Run([str(dn.REPO / "benchmarks" / "bench_x.py"), "--json", "a b.json"])
    kept = run.write(path, {"best_s": 1.0})
    assert json.loads(path.read_text()) == kept and kept["best_s"] == 1.0
    assert MACHINE == set(kept["machine"]) and kept["machine"]["cores"] >= 1
    assert kept["machine"]["command"] == "python benchmarks/bench_x.py --json 'a b.json'"
    assert 0 <= kept["machine"]["others_cpu_pct"] and 0 <= kept["machine"]["steal_pct"]
    with pytest.raises(TypeError):  # fails before writing: the old file stays
        run.write(path, {"best_s": object()})
    assert json.loads(path.read_text())["best_s"] == 1.0
    assert [p.name for p in tmp_path.iterdir()] == ["figures.json"]
    import turbineshell.files

    def no_rename(src, dst):
        assert json.loads(Path(src).read_text())["best_s"] == 2.0  # written beside it
        raise OSError("interrupted")

    monkeypatch.setattr(turbineshell.files.os, "replace", no_rename)
    with pytest.raises(OSError):  # fails at the rename: the old file stays, no temporary
        run.write(path, {"best_s": 2.0})
    assert json.loads(path.read_text())["best_s"] == 1.0
    assert [p.name for p in tmp_path.iterdir()] == ["figures.json"]


def test_the_campaign_benchmark_counts_every_product_the_kernel_does():
    """The honest count (issue 25): the plant step and output map for both controllers,
    and for the robust one its observer's prediction (the nominal temperatures' product,
    the disturbances added, the four end cells' shares) and update ``L e`` at each
    sample, from the observer's own matrices; the kept figures use it."""
    import importlib.util

    from turbineshell.core.controller import controller_preset, thermocouple_check

    spec = importlib.util.spec_from_file_location(
        "bench_campaign", dn.REPO / "benchmarks" / "bench_campaign.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    robust, paper = (bench.flops_per_scenario_step(c) for c in ("robust", "paper"))
    assert set(paper) == {"plant step", "output map"}
    design = thermocouple_check(controller_preset("robust")).design
    n_states, n_zones = design.gain.shape
    nt = n_states - n_zones
    assert robust["plant step"] == paper["plant step"] == 2 * nt * (nt + 1)
    assert robust["observer update"] == 2 * design.gain.size
    assert robust["observer prediction"] == 2 * nt * (nt + 1) + n_zones + 2 * 4
    # a controller sampling every other step does the observer's work half as often
    halved = bench.flops_per_scenario_step("robust", dt_s=30.0)
    assert halved["observer update"] == robust["observer update"] / 2
    kept = _kept("campaign")["robust"]
    assert kept["flop_per_scenario_step"] == robust
    assert kept["batch_flop"] == pytest.approx(
        sum(robust.values()) * kept["scenarios"] * kept["hours"] * 3600 / kept["dt_s"])
