"""The fault-tolerance campaign runner (orchestration/campaign.py and campaign_report.py).

Reproducibility, chunking, resume after a real SIGKILL, the Dask local cluster, the
refusal to mix definitions, campaign-file validation, the report and the SQLite store.
Scenario tables are read whole from SQLite (every column, ordered by row, combo, draw).

The normaliser (a >= 300 h uncontrolled cooldown, ~2 s) is a pure function of
(duration, step): in-process runs share one memoised value; the CLI subprocesses compute
their own, so the resume test also checks both agree.
"""

from __future__ import annotations

import csv
import functools
import json
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pytest

from orchestration import campaign as campaign_mod
from orchestration.campaign import Campaign, CampaignError, Store, execute, load_campaign, plan
from orchestration.faults import parse_fault
from turbineshell.core.parameters import PlantConditions
from turbineshell.core.scenarios import FACTOR_KINDS, ZONE_KINDS, variability

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "orchestration" / "campaign.py"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TABLE_QUERY = "SELECT * FROM scenarios ORDER BY row, combo, draw"
COLUMNS = ("row", "combo", "draw", "zones", "faults", "peak_to_peak_pct", "mid_max_pct",
           "mid_min_pct", "max_abs_deflection_pct", "max_deflection_mm", "relay_ops_total",
           "relay_ops_max_zone", "blanket_max_degC", "heater_energy_kWh")
FLOAT_COLUMNS = [i for i, c in enumerate(COLUMNS) if c.endswith(("_pct", "_mm", "_degC", "_kWh"))]
NOT_FACTORS = ("n_zones", "heater_failed", "heater_stuck_on")

HEAD = {"name": "small", "seed": 7, "draws": 1, "duration_h": 4, "step_s": 60}
ROWS = [
    {"name": "1 failed", "kind": "failed", "k": 1, "draws": 0, "paper_pct": 22},
    {"name": "1 stuck on", "kind": "stuck_on", "k": 1},
    {"name": "1 air gap", "kind": "airgap", "k": 1, "factor": 20},
    {"name": "lower losses x6", "kind": "loss_lower", "factor": 6, "draws": 3},
]
# resume test: 30 chunks of 2 scenarios, ~0.2 s each
KILL_HEAD = {"name": "kill", "seed": 11, "draws": 2, "duration_h": 20, "step_s": 60}
KILL_ROWS = [
    {"name": "1 failed", "kind": "failed", "k": 1},
    {"name": "1 stuck on", "kind": "stuck_on", "k": 1, "draws": 0},
]

_memo_normaliser = functools.cache(campaign_mod.nominal_uncontrolled_peak_m)


@pytest.fixture(scope="module", autouse=True)
def _shared_normaliser():
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(campaign_mod, "nominal_uncontrolled_peak_m", _memo_normaliser)
        yield


# --------------------------------------------------------------------------- helpers


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def write_toml(path: Path, head: dict, rows: list[dict]) -> Path:
    lines = ["[campaign]", *(f"{k} = {_toml_value(v)}" for k, v in head.items())]
    for row in rows:
        lines += ["", "[[row]]", *(f"{k} = {_toml_value(v)}" for k, v in row.items())]
    path.write_text("\n".join(lines) + "\n")
    return path


def connect_ro(folder: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{Path(folder) / 'campaign.sqlite'}?mode=ro", uri=True,
                           timeout=0.2)


def read_table(folder: Path) -> list[tuple]:
    db = connect_ro(folder)
    try:
        header = [d[0] for d in db.execute("SELECT * FROM scenarios LIMIT 0").description]
        assert tuple(header) == COLUMNS
        return db.execute(TABLE_QUERY).fetchall()
    finally:
        db.close()


def query(folder: Path, sql: str, args=()) -> list[tuple]:
    db = connect_ro(folder)
    try:
        return db.execute(sql, args).fetchall()
    finally:
        db.close()


def run_cli(args, cwd, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def assert_usage_error(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "campaign.py: error:" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    for needle in needles:
        assert needle in proc.stderr, (needle, proc.stderr)


def expected_keys(campaign: Campaign) -> list[tuple]:
    keys = []
    for row in campaign.rows:
        draws = range(1, row.draws + 1) if row.draws else [0]
        keys += [(row.name, c, d) for c in range(row.n_combinations) for d in draws]
    return sorted(keys)


def chunk_scenarios(campaign: Campaign, chunk) -> list[tuple]:
    """``(row name, combo, draw)`` of the scenarios a chunk simulates."""
    segments = campaign_mod.groups(campaign)[chunk.group]
    return [(row.name, c, d) for row, c, d in campaign_mod.resolve(segments, chunk.start,
                                                                   chunk.stop)]


def differing(a: list[tuple], b: list[tuple]) -> list[tuple]:
    return [(x, y) for x, y in zip(a, b, strict=True) if x != y]


@dataclass
class Run:
    toml: Path
    campaign: Campaign
    folder: Path
    table: list[tuple]


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> Run:
    """The small campaign, seed 7, default chunking, in this process."""
    root = tmp_path_factory.mktemp("baseline")
    toml = write_toml(root / "small.toml", HEAD, ROWS)
    campaign = load_campaign(toml)
    folder = root / "out"
    assert execute(campaign, folder, progress=False, log=None) == folder / "campaign.sqlite"
    return Run(toml, campaign, folder, read_table(folder))


@pytest.fixture(scope="module")
def chunked3(baseline, tmp_path_factory) -> Run:
    folder = tmp_path_factory.mktemp("chunked3") / "out"
    execute(baseline.campaign, folder, chunk_size=3, progress=False, log=None)
    return Run(baseline.toml, baseline.campaign, folder, read_table(folder))


# --------------------------------------------------------------------------- 1. reproducible


def test_same_definition_and_seed_reproduce_the_table(baseline, tmp_path):
    assert len(baseline.table) == baseline.campaign.n_scenarios == 20 + 20 + 20 + 3
    assert [r[:3] for r in baseline.table] == expected_keys(baseline.campaign)
    execute(load_campaign(baseline.toml), tmp_path / "again", progress=False, log=None)
    assert read_table(tmp_path / "again") == baseline.table


def test_other_seed_changes_varied_rows_only(baseline, tmp_path):
    other = load_campaign(baseline.toml, seed=8)
    assert other.seed == 8 and other.rows == baseline.campaign.rows
    execute(other, tmp_path / "seed8", progress=False, log=None)
    table = read_table(tmp_path / "seed8")
    assert [r[:5] for r in table] == [r[:5] for r in baseline.table]
    draws = {r.name: r.draws for r in other.rows}
    for a, b in zip(baseline.table, table, strict=True):
        if draws[a[0]] >= 1:  # a variability draw: every scenario's numbers move
            assert a[5:] != b[5:], a
        else:  # draws = 0: the nominal plant, whatever the seed
            assert a == b
    assert any(draws[r[0]] == 0 for r in table) and any(draws[r[0]] >= 1 for r in table)


@pytest.mark.parametrize("seed", [0, 7, 20160101])
def test_draw_zero_is_the_nominal_plant(seed):
    nominal = variability(seed, 0)
    assert nominal == PlantConditions(n_zones=20)
    factors = {k: v for k, v in asdict(nominal).items() if k not in NOT_FACTORS}
    assert factors and all(np.all(np.asarray(v) == 1.0) for v in factors.values())
    assert not any(nominal.heater_failed) and not any(nominal.heater_stuck_on)


def test_variability_draws_are_seeded_by_seed_and_draw():
    a = variability(7, 2)
    assert a == variability(7, 2)
    assert a != variability(8, 2) and a != variability(7, 3)
    rng = np.random.default_rng([7, 2])
    np.testing.assert_array_equal(a.contact_resistance_factor, rng.uniform(0.5, 1.5, 20))
    np.testing.assert_array_equal(a.ambient_loss_factor, rng.uniform(0.75, 1.25, 20))
    assert a.rotor_htc_factor == rng.uniform(0.75, 1.25, 1)[0]
    assert a.interhalf_htc_factor == rng.uniform(0.75, 1.25, 1)[0]
    assert min(a.contact_resistance_factor) >= 0.5 and max(a.contact_resistance_factor) <= 1.5


# --------------------------------------------------------------------------- 2. chunking


def test_plan_covers_every_scenario_once_in_fixed_order(baseline):
    for size in (1, 2, 3, 7, 2000):
        chunks = plan(baseline.campaign, size)
        assert chunks == plan(baseline.campaign, size)
        ids = [c.id for c in chunks]
        assert len(ids) == len(set(ids))
        scenarios = [s for c in chunks for s in chunk_scenarios(baseline.campaign, c)]
        assert len(scenarios) == sum(c.size for c in chunks) == baseline.campaign.n_scenarios
        assert sorted(scenarios) == expected_keys(baseline.campaign)
        assert all(0 < c.size <= size for c in chunks)
    # batch groups: inputs of draw 0 (1 failed), of draw 1 (1 stuck on), air gap, losses
    assert len(plan(baseline.campaign, 3)) == 7 + 7 + 7 + 1
    assert len(plan(baseline.campaign, 2000)) == 4


def test_chunk_size_does_not_change_results_beyond_rounding(baseline, chunked3):
    assert query(chunked3.folder, "SELECT COUNT(*) FROM chunks") == [(22,)]
    assert len(chunked3.table) == len(baseline.table)
    for a, b in zip(chunked3.table, baseline.table, strict=True):
        assert [v for i, v in enumerate(a) if i not in FLOAT_COLUMNS] == \
               [v for i, v in enumerate(b) if i not in FLOAT_COLUMNS]
        np.testing.assert_allclose([a[i] for i in FLOAT_COLUMNS], [b[i] for i in FLOAT_COLUMNS],
                                   rtol=1e-9, atol=0, err_msg=str(a[:3]))


def test_chunk_size_gives_bit_identical_tables(baseline, chunked3):
    assert differing(chunked3.table, baseline.table) == []


# --------------------------------------------------------------------------- 3. resume


def _committed_chunks(db_path: Path) -> int | None:
    if not db_path.exists():
        return None
    try:
        db = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=0.05)
        try:
            return db.execute("SELECT COUNT(*) FROM chunks").fetchone()[0]
        finally:
            db.close()
    except sqlite3.DatabaseError:  # database is locked, no such table yet, ...
        return None


@pytest.mark.slow
def test_resume_after_sigkill_matches_uninterrupted_run(tmp_path):
    toml = write_toml(tmp_path / "kill.toml", KILL_HEAD, KILL_ROWS)
    campaign = load_campaign(toml)
    chunks = plan(campaign, 2)
    assert len(chunks) == 30
    out = tmp_path / "killed"
    command = [sys.executable, str(SCRIPT), "run", str(toml), "--out", str(out),
               "--chunk-size", "2", "--no-progress", "--no-report"]
    proc = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            n = _committed_chunks(out / "campaign.sqlite")
            if n is not None and n >= 2:
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.02)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == -signal.SIGKILL, ("the run ended before the kill", stderr)

    by_id = {c.id: c for c in chunks}
    done = [r[0] for r in query(out, "SELECT id FROM chunks")]
    assert 2 <= len(done) < len(chunks)
    assert set(done) <= set(by_id)
    # one transaction per chunk: exactly the scenarios of the committed chunks are stored
    stored = sorted(query(out, "SELECT row, combo, draw FROM scenarios"))
    assert stored == sorted(s for i in done for s in chunk_scenarios(campaign, by_id[i]))

    resumed = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "Traceback" not in resumed.stderr
    left = campaign.n_scenarios - len(stored)
    assert (f"{campaign.n_scenarios} scenarios in {len(chunks)} chunks, {left} to run "
            f"({len(done)} chunks already done)") in resumed.stdout

    ids = [r[0] for r in query(out, "SELECT id FROM chunks")]
    assert len(ids) == len(set(ids))
    assert sorted(ids) == sorted(c.id for c in chunks)

    execute(campaign, tmp_path / "straight", chunk_size=2, progress=False, log=None)
    straight = read_table(tmp_path / "straight")
    assert [r[:3] for r in straight] == expected_keys(campaign)
    assert query(out, "SELECT value FROM meta WHERE key = 'normaliser_m'") == \
           query(tmp_path / "straight", "SELECT value FROM meta WHERE key = 'normaliser_m'")
    assert read_table(out) == straight
    assert query(out, "SELECT * FROM draws ORDER BY draw") == \
           query(tmp_path / "straight", "SELECT * FROM draws ORDER BY draw")


def test_rerun_of_a_finished_campaign_runs_nothing(baseline, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(baseline.folder, folder)
    logged = []
    execute(load_campaign(baseline.toml), folder, progress=False, log=logged.append)
    assert logged == ["campaign 'small': 63 scenarios in 4 chunks, 0 to run "
                      "(4 chunks already done)"]
    assert read_table(folder) == baseline.table


# --------------------------------------------------------------------------- 4. Dask


def _children() -> set[int]:
    import psutil

    pids = set()
    for child in psutil.Process().children(recursive=True):
        try:
            if "resource_tracker" not in " ".join(child.cmdline()):
                pids.add(child.pid)
        except psutil.Error:  # exited meanwhile
            pass
    return pids


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_table(baseline, tmp_path):
    before = _children()
    execute(baseline.campaign, tmp_path / "dask", scheduler="local", workers=2,
            progress=False, log=None)
    assert read_table(tmp_path / "dask") == baseline.table
    ids = [r[0] for r in query(tmp_path / "dask", "SELECT id FROM chunks")]
    assert sorted(ids) == sorted(c.id for c in plan(baseline.campaign, 2000))
    deadline = time.monotonic() + 30  # the cluster's worker processes are gone
    while _children() - before and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _children() - before == set()


# --------------------------------------------------------------------------- 5. mixing


def test_refuses_to_mix_definitions(baseline, tmp_path):
    folder = tmp_path / "mixed"
    shutil.copytree(baseline.folder, folder)
    others = [load_campaign(baseline.toml, seed=8), load_campaign(baseline.toml, draws=2),
              load_campaign(baseline.toml, rows=["1 failed"]),
              load_campaign(write_toml(tmp_path / "longer.toml", {**HEAD, "duration_h": 6},
                                       ROWS))]
    for other in others:
        with pytest.raises(CampaignError, match="different campaign definition") as err:
            execute(other, folder, progress=False, log=None)
        assert str(folder) in str(err.value)
    assert read_table(folder) == baseline.table
    definition = query(folder, "SELECT value FROM meta WHERE key = 'definition'")
    assert definition == [(baseline.campaign.to_json(),)]

    toml = write_toml(tmp_path / "other.toml", {**HEAD, "seed": 9}, ROWS)
    proc = run_cli(["run", toml, "--out", folder, "--no-progress", "--no-report"], tmp_path)
    assert_usage_error(proc, str(folder), "different campaign definition")
    assert read_table(folder) == baseline.table


# --------------------------------------------------------------------------- 6. validation

BASE_ROW = {"name": "a", "kind": "failed", "k": 1}
VALIDATION_CASES = [
    ("campaign-key", {"drawz": 2}, [BASE_ROW], None, ["drawz", "[campaign]"]),
    ("row-key", {}, [{**BASE_ROW, "fator": 20}], None, ["fator", "row 1"]),
    ("kind", {}, [{**BASE_ROW, "kind": "melted"}], None,
     ["'melted'", *ZONE_KINDS, *FACTOR_KINDS]),
    *[(f"k{k}-{kind}", {}, [{**BASE_ROW, "kind": kind, "k": k}], None, [f"k = {k}", "'a'"])
      for kind in ZONE_KINDS for k in (0, 21)],
    ("no-name", {}, [{"kind": "failed", "k": 1}], None, ["row 1", "'name'"]),
    ("duplicate", {}, [BASE_ROW, {**BASE_ROW, "k": 2}], None, ["unique", "'a'"]),
    ("duration", {"duration_h": 1.01}, [BASE_ROW], None, ["duration_h", "step_s = 60"]),
    ("rows", {}, [BASE_ROW], ["a", "nope"], ["--rows", "'nope'", "'a'"]),
    ("no-rows", {}, [], None, ["no [[row]]"]),
    pytest.param("duration-value", {"duration_h": 1.01}, [BASE_ROW], None, ["1.01"],
                 id="duration-value"),
    pytest.param("step-zero", {"step_s": 0}, [BASE_ROW], None, ["step_s"], id="step-zero"),
    *[pytest.param(f"{key}-text", {key: "x"}, [BASE_ROW], None, [key, "'x'"],
                   id=f"{key}-text")
      for key in ("seed", "draws", "duration_h")],
    pytest.param("negative-seed", {"seed": -1}, [BASE_ROW], None, ["seed", "-1"],
                 id="negative-seed"),
    pytest.param("k-fraction", {}, [{**BASE_ROW, "k": 1.7}], None, ["k", "1.7"],
                 id="k-fraction"),
]


VALIDATION_CASES = [c if hasattr(c, "marks") else pytest.param(*c, id=c[0])
                    for c in VALIDATION_CASES]


@pytest.mark.parametrize("case, head, rows, only, needles", VALIDATION_CASES)
def test_load_campaign_rejects_bad_definitions(tmp_path, case, head, rows, only, needles):
    toml = write_toml(tmp_path / f"{case}.toml", {**HEAD, "duration_h": 2, **head}, rows)
    with pytest.raises(CampaignError) as err:
        load_campaign(toml, rows=only)
    for needle in needles:
        assert needle in str(err.value), (needle, str(err.value))


def test_load_campaign_applies_defaults_and_overrides(tmp_path):
    toml = write_toml(tmp_path / "d.toml", {"seed": 3}, [
        BASE_ROW, {"name": "b", "kind": "loss_upper", "factor": 7, "draws": 5}])
    c = load_campaign(toml)
    assert (c.name, c.seed, c.draws, c.duration_s, c.dt_s) == ("d", 3, 1, 300 * 3600.0, 60.0)
    assert [(r.name, r.k, r.draws, r.n_scenarios) for r in c.rows] == [("a", 1, 1, 20),
                                                                      ("b", 0, 5, 5)]
    c = load_campaign(toml, draws=0, seed=4, rows=["b"])
    assert c.seed == 4 and [(r.name, r.draws, r.n_scenarios) for r in c.rows] == [("b", 0, 1)]


def test_cli_bad_campaign_file_exits_2(tmp_path):
    toml = write_toml(tmp_path / "bad.toml", HEAD, [{**BASE_ROW, "kind": "melted"}])
    proc = run_cli(["run", toml, "--out", tmp_path / "out", "--no-progress"], tmp_path)
    assert_usage_error(proc, "'melted'", "stuck_on")
    assert not (tmp_path / "out").exists()
    broken = tmp_path / "broken.toml"
    broken.write_text("[campaign\nname = 1\n")
    assert_usage_error(run_cli(["run", broken, "--out", tmp_path / "out"], tmp_path),
                       str(broken))


def test_cli_report_without_sqlite_and_bogus_scheduler_exit_2(tmp_path):
    assert_usage_error(run_cli(["report", tmp_path], tmp_path), "no campaign.sqlite")
    toml = write_toml(tmp_path / "ok.toml", {**HEAD, "duration_h": 2}, [BASE_ROW])
    proc = run_cli(["run", toml, "--out", tmp_path / "out", "--scheduler", "bogus",
                    "--no-progress"], tmp_path)
    assert_usage_error(proc, "'bogus'")
    assert not (tmp_path / "out").exists()
    proc = run_cli(["run", toml, "--chunk-size", "0"], tmp_path)  # argparse's own check
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_cli_zero_step_exits_2(tmp_path):
    toml = write_toml(tmp_path / "z.toml", {**HEAD, "step_s": 0}, [BASE_ROW])
    assert_usage_error(run_cli(["run", toml, "--out", tmp_path / "out"], tmp_path), "step_s")


def test_cli_report_of_unbound_store_exits_2(tmp_path):
    Store(tmp_path / "campaign.sqlite").close()  # what execute() leaves before bind()
    assert_usage_error(run_cli(["report", tmp_path], tmp_path), str(tmp_path))


# --------------------------------------------------------------------------- 7. report


def test_report_writes_figure_and_tables(baseline, tmp_path):
    folder = tmp_path / "rep"
    shutil.copytree(baseline.folder, folder)
    proc = run_cli(["report", folder], tmp_path)
    assert proc.returncode == 0, proc.stderr
    names = ("figure8.png", "table1.csv", "table1.md")
    assert sorted(Path(p).name for p in proc.stdout.split()) == sorted(names)
    assert (folder / "figure8.png").read_bytes()[:8] == PNG_SIGNATURE

    rows = baseline.campaign.rows
    md = (folder / "table1.md").read_text().splitlines()
    assert "paper %" in md[0] and md[1].startswith("|---")
    assert len(md) == 2 + len(rows)
    for line, row in zip(md[2:], rows, strict=True):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        assert cells[:3] == [row.name, str(row.n_scenarios),
                             "—" if row.paper_pct is None else f"{row.paper_pct:g}"]
    assert "| 1 failed | 20 | 22 |" in md[2]

    with open(folder / "table1.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [t["row"] for t in table] == [r.name for r in rows]
    for t, row in zip(table, rows, strict=True):
        ptp = [r[0] for r in query(folder, "SELECT peak_to_peak_pct FROM scenarios "
                                           "WHERE row = ?", (row.name,))]
        assert int(t["scenarios"]) == row.n_scenarios == len(ptp)
        assert float(t["worst_pct"]) == max(ptp)
        assert float(t["median_pct"]) == pytest.approx(np.median(ptp), rel=1e-12)
        worst = query(folder, "SELECT faults, draw FROM scenarios WHERE row = ? "
                              "AND peak_to_peak_pct = ?", (row.name, max(ptp)))
        assert (t["worst_faults"], int(t["worst_draw"])) in worst
        assert t["paper_pct"] == ("" if row.paper_pct is None else str(row.paper_pct))


# --------------------------------------------------------------------------- 8. store


def test_store_contents(baseline):
    campaign, folder = baseline.campaign, baseline.folder
    rows = {r.name: r for r in campaign.rows}
    meta = dict(query(folder, "SELECT key, value FROM meta"))
    assert meta["definition"] == campaign.to_json()
    normaliser = float(meta["normaliser_m"])
    assert normaliser == _memo_normaliser(campaign.duration_s, campaign.dt_s) > 0

    examples = {("1 failed", 6): ("7", "failed:7"), ("1 stuck on", 19): ("20", "stuck_on:20"),
                ("1 air gap", 2): ("3", "airgap:3:20"),
                ("lower losses x6", 0): ("", "loss_lower:6")}
    seen = set()
    for rec in baseline.table:
        s = dict(zip(COLUMNS, rec, strict=True))
        row = rows[s["row"]]
        combo = row.combination(s["combo"])
        assert s["zones"] == ",".join(map(str, combo))
        assert s["faults"] == " ".join(row.fault_specs(combo))
        if (s["row"], s["combo"]) in examples:
            assert (s["zones"], s["faults"]) == examples[s["row"], s["combo"]]
            seen.add((s["row"], s["combo"]))
        fault = parse_fault(s["faults"])  # run.py's grammar
        assert (fault.kind, fault.zones, fault.onset_s) == (row.kind, combo, 0.0)
        if row.kind in ("airgap", *FACTOR_KINDS):
            assert fault.factor == row.factor
        assert s["peak_to_peak_pct"] == pytest.approx(s["mid_max_pct"] - s["mid_min_pct"],
                                                      rel=0, abs=1e-9)
        assert s["peak_to_peak_pct"] >= 0
        assert s["max_abs_deflection_pct"] >= max(abs(s["mid_max_pct"]),
                                                  abs(s["mid_min_pct"])) - 1e-9
        assert s["max_deflection_mm"] == pytest.approx(
            s["max_abs_deflection_pct"] * normaliser * 10.0, rel=1e-12)
        assert 0 <= s["relay_ops_max_zone"] <= s["relay_ops_total"]
        assert s["heater_energy_kWh"] >= 0
    assert seen == set(examples)
    assert [r[:5] for r in baseline.table if (r[0], r[1]) == ("1 air gap", 2)] == \
           [("1 air gap", 2, 1, "3", "airgap:3:20")]

    draws = dict(query(folder, "SELECT draw, factors FROM draws"))
    assert sorted(draws) == sorted({r[2] for r in baseline.table}) == [0, 1, 2, 3]
    for d, text in draws.items():
        expected = {k: v for k, v in asdict(variability(campaign.seed, d)).items()
                    if k not in NOT_FACTORS}
        assert json.loads(text) == json.loads(json.dumps(expected))
        assert json.loads(text)["contact_resistance_factor"] == \
               list(variability(campaign.seed, d).contact_resistance_factor)
    assert set(json.loads(draws[0])["ambient_loss_factor"]) == {1.0}

    chunks = query(folder, "SELECT id, seconds FROM chunks")
    assert sorted(c[0] for c in chunks) == sorted(c.id for c in plan(campaign, 2000))
    assert all(c[1] > 0 for c in chunks)


def test_normaliser_cache_returns_the_computed_value_bit_for_bit(tmp_path, monkeypatch):
    """The cached normaliser is the uncontrolled cooldown's peak itself, and a changed
    core (another digest) does not read it."""
    from turbineshell.core import preset
    from turbineshell.core.closed_loop import uncontrolled_peak_m

    normaliser = _memo_normaliser.__wrapped__  # the module's own, not the memo
    monkeypatch.setattr(campaign_mod, "_cache_dir", lambda: tmp_path)
    first = normaliser(300 * 3600.0, 60.0)
    (cached,) = tmp_path.glob("normaliser-*.txt")
    assert first == uncontrolled_peak_m(*preset(), 300 * 3600.0, 60.0)
    cached.write_text(repr(2 * first))  # proves the second call reads the file
    assert normaliser(300 * 3600.0, 60.0) == 2 * first
    monkeypatch.setattr(campaign_mod, "_core_digest", lambda: "another-core")
    assert normaliser(300 * 3600.0, 60.0) == first


def test_run_batch_refuses_an_empty_batch_and_a_bad_sub_batch():
    from turbineshell.core import preset
    from turbineshell.core.controller import ControllerParameters
    from turbineshell.core.scenarios import run_batch

    params, profile = preset()
    with pytest.raises(ValueError, match="scenarios is empty"):
        run_batch(params, profile, ControllerParameters(), [], 1)
    with pytest.raises(ValueError, match=r"sub_batch = 50 must be a positive multiple of 32"):
        run_batch(params, profile, ControllerParameters(), [("row", 0, 1)], 1, sub_batch=50)
