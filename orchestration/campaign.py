"""The brute-force fault-tolerance campaign (the paper's Section V): run, resume, report.

    python orchestration/campaign.py run campaigns/paper.toml [--out DIR] [--scheduler local]
    python orchestration/campaign.py report DIR

A campaign is a TOML file (``campaigns/paper.toml`` is the paper's study):
``[campaign]`` with ``name``, ``seed``, ``draws``, ``duration_h``, ``step_s``,
and one ``[[row]]`` per line of the paper's Table 1 (``name``, ``kind``, ``k``,
``factor``, ``draws``, ``paper_pct``; see :class:`turbineshell.core.scenarios.StudyRow`).

The work is cut into chunks, each simulated as one batch by the physics
core, the same closed loop the FMU co-simulation runs. Every scenario
``(row, combination, draw)`` has its own component-variability draw, seeded
by the campaign seed, its faults (kind, k, factor, combination; not the row
name) and the draw number (:func:`turbineshell.core.scenarios.scenario_key`),
so it has a system of its own, except under draw 0, the nominal plant. The
chunks keep the grouping by batch groups (heater-input faults of one draw
number across rows; each other row on its own) for their ids; the compiled
engine (:mod:`turbineshell.batch`) steps every scenario run by run anyway, at
the same cost whether it shares its system or not. Results go to an SQLite
file, ``campaign.sqlite``, one transaction per chunk: a table ``scenarios``
(faults and metrics) and a table ``variability`` (the scenario's draw, one
REAL column per factor, before its faults are applied), both keyed by
``(row, combo, draw)``. A campaign killed at any moment loses at most the
chunks in flight, and ``run`` on the same folder resumes with the rest. Every
number is a function of (seed, faults, draw) only, so chunking, worker count
and resuming do not change results. The store is integrity-checked when opened
(a truncated, garbage or page-corrupted file is refused, exit 2), and a folder
is locked (``campaign.lock``) while a campaign runs in it: a second one there
is refused at once.

Scale-out: ``--scheduler local`` starts a Dask distributed local cluster
(``--workers`` processes, one thread and one BLAS thread each),
``--scheduler tcp://HOST:8786`` uses an existing cluster (start its workers
with ``OPENBLAS_NUM_THREADS=1`` and one thread per core), ``--scheduler none``
(default) runs in this process.

Exit status: 0 done, 2 bad arguments or campaign file, 130 interrupted by Ctrl-C
(SIGINT), 143 by SIGTERM (resumable: a chunk is stored whole or not at all).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import signal
import sqlite3
import sys
import threading
import time
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from orchestration.interrupts import Interrupted, stop_on_signals  # noqa: E402
from turbineshell.core.parameters import PlantConditions  # noqa: E402
from turbineshell.core.scenarios import (  # noqa: E402
    INPUT_KINDS,
    StudyRow,
    variability_columns,
)

EXIT_OK, EXIT_USAGE = 0, 2
#: The variability table's factor columns (every study plant has 20 zones).
VARIABILITY_COLUMNS = tuple(variability_columns(PlantConditions(n_zones=20)))
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS variability (
    row TEXT NOT NULL, combo INTEGER NOT NULL, draw INTEGER NOT NULL,
    """ + "".join(f"{name} REAL NOT NULL, " for name in VARIABILITY_COLUMNS) + """
    PRIMARY KEY (row, combo, draw));
CREATE TABLE IF NOT EXISTS chunks (
    id TEXT PRIMARY KEY, batch_group TEXT NOT NULL,
    start INTEGER NOT NULL, stop INTEGER NOT NULL, seconds REAL NOT NULL);
CREATE TABLE IF NOT EXISTS scenarios (
    row TEXT NOT NULL, combo INTEGER NOT NULL, draw INTEGER NOT NULL,
    zones TEXT NOT NULL, faults TEXT NOT NULL,
    peak_to_peak_pct REAL NOT NULL, mid_max_pct REAL NOT NULL, mid_min_pct REAL NOT NULL,
    max_abs_deflection_pct REAL NOT NULL, max_deflection_mm REAL NOT NULL,
    relay_ops_total INTEGER NOT NULL, relay_ops_max_zone INTEGER NOT NULL,
    blanket_max_degC REAL NOT NULL, heater_energy_kWh REAL NOT NULL,
    flagged_zones INTEGER NOT NULL, false_alarms INTEGER NOT NULL, first_detection_h REAL,
    PRIMARY KEY (row, combo, draw));
"""


class CampaignError(ValueError):
    """A campaign file or option that cannot be used; the message says why."""


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign definition."""

    name: str
    seed: int
    draws: int
    duration_s: float
    dt_s: float
    rows: tuple[StudyRow, ...]
    controller: str = "robust"
    isolation: bool = True

    @property
    def n_scenarios(self) -> int:
        """Scenarios of all rows."""
        return sum(r.n_scenarios for r in self.rows)

    def to_json(self) -> str:
        """The definition as canonical JSON (what a store is bound to)."""
        return json.dumps({"name": self.name, "seed": self.seed, "draws": self.draws,
                           "duration_s": self.duration_s, "dt_s": self.dt_s,
                           "controller": self.controller, "isolation": self.isolation,
                           "rows": [asdict(r) for r in self.rows]}, sort_keys=True)

    def plant(self):
        """``(ShellParameters, HotShutdownProfile)``: the preset with this campaign's
        isolation-contactor setting."""
        from dataclasses import replace

        from turbineshell.core import preset

        params, profile = preset()
        return replace(params, isolation_contactors=self.isolation), profile

    def controller_parameters(self, params):
        """The campaign's controller for plant ``params``."""
        from turbineshell.core.controller import controller_preset

        return controller_preset(self.controller, params)


@dataclass(frozen=True)
class Chunk:
    """One unit of work: scenarios ``[start, stop)`` of one batch group.

    Group ``inputs|D`` holds every scenario of draw number ``D`` whose faults
    only change heater inputs (failed and stuck-on rows, in file order). A row
    whose faults change the matrix (air gaps, losses) is a group of its own over
    all its draws and combinations. The grouping fixes the chunk ids (what a
    resume matches); it no longer means a shared system: every scenario has its
    own draw, so only the nominal plant (``inputs|0``) is shared, and the
    compiled engine steps each scenario on its own either way.
    """

    group: str
    start: int
    stop: int

    @property
    def id(self) -> str:
        """Stable name of the chunk in the store: group, start and stop."""
        return f"{self.group}|{self.start}-{self.stop}"

    @property
    def size(self) -> int:
        """Number of scenarios in the chunk."""
        return self.stop - self.start


def _draws_of(row: StudyRow) -> range:
    return range(1, row.draws + 1) if row.draws else range(0, 1)


def groups(campaign: Campaign) -> dict[str, list[tuple[StudyRow, tuple[int, ...]]]]:
    """Each batch group as segments ``(row, draws)``, in a fixed order."""
    out: dict[str, list] = {}
    for row in campaign.rows:
        if row.kind in INPUT_KINDS:
            for d in _draws_of(row):
                out.setdefault(f"inputs|{d}", []).append((row, (d,)))
        else:
            out[row.name] = [(row, tuple(_draws_of(row)))]
    return out


def resolve(segments, start: int, stop: int) -> list[tuple[StudyRow, int, int]]:
    """Scenarios ``[start, stop)`` of a group as ``(row, combination, draw)``."""
    scenarios, offset = [], 0
    for row, draws in segments:
        for draw in draws:
            n = row.n_combinations
            lo, hi = max(start - offset, 0), min(stop - offset, n)
            scenarios += [(row, c, draw) for c in range(lo, hi)]
            offset += n
    return scenarios


_CAMPAIGN_KEYS = {"name", "seed", "draws", "duration_h", "step_s", "controller", "isolation"}
_ROW_KEYS = {"name", "kind", "k", "factor", "draws", "paper_pct"}


def load_campaign(path: Path, draws: int | None = None, seed: int | None = None,
                  rows: list[str] | None = None, controller: str | None = None,
                  isolation: bool | None = None) -> Campaign:
    """Parse and validate a campaign file (and command-line overrides)."""
    from turbineshell.core.controller import CONTROLLER_NAMES, DEFAULT_CONTROLLER

    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise CampaignError(f"campaign file {path}: {err}") from None
    head = data.get("campaign")
    if not isinstance(head, dict):
        raise CampaignError(f"campaign file {path}: missing [campaign] table")
    unknown = set(head) - _CAMPAIGN_KEYS
    if unknown:
        raise CampaignError(f"campaign file {path}: unknown [campaign] keys {sorted(unknown)}; "
                            f"valid keys are {sorted(_CAMPAIGN_KEYS)}")
    where = f"campaign file {path}"
    n_draws = _integer(head.get("draws", 1) if draws is None else draws, f"{where}: draws", 0)
    parsed = []
    for i, raw in enumerate(data.get("row", []), start=1):
        unknown = set(raw) - _ROW_KEYS
        if unknown:
            raise CampaignError(f"campaign file {path}: row {i}: unknown keys "
                                f"{sorted(unknown)}; valid keys are {sorted(_ROW_KEYS)}")
        try:
            row_draws = n_draws if draws is not None else raw.get("draws", n_draws)
            paper = raw.get("paper_pct")
            parsed.append(StudyRow(
                name=str(raw["name"]), kind=str(raw["kind"]),
                k=_integer(raw.get("k", 0), f"{where}: row {i}: k", 0),
                factor=_number(raw.get("factor", 1.0), f"{where}: row {i}: factor"),
                draws=_integer(row_draws, f"{where}: row {i}: draws", 0),
                paper_pct=None if paper is None else _number(paper, f"{where}: row {i}: "
                                                                   "paper_pct")))
        except KeyError as err:
            raise CampaignError(f"campaign file {path}: row {i} needs {err}") from None
        except (TypeError, ValueError) as err:
            raise CampaignError(f"campaign file {path}: row {i}: {err}") from None
    if rows:
        known = {r.name for r in parsed}
        missing = [r for r in rows if r not in known]
        if missing:
            raise CampaignError(f"--rows {missing} not in {path}: rows are {sorted(known)}")
        parsed = [r for r in parsed if r.name in rows]
    if not parsed:
        raise CampaignError(f"campaign file {path}: no [[row]] entries")
    names = [r.name for r in parsed]
    if len(set(names)) != len(names):
        raise CampaignError(f"campaign file {path}: row names must be unique, got {names}")
    hours = _number(head.get("duration_h", 300), f"{where}: duration_h")
    dt_s = _number(head.get("step_s", 60), f"{where}: step_s")
    if hours <= 0 or dt_s <= 0:
        raise CampaignError(f"{where}: duration_h = {hours:g} and step_s = {dt_s:g} must both "
                            "be positive")
    duration_s = hours * 3600.0
    steps = duration_s / dt_s
    if steps < 1 or abs(steps - round(steps)) > 1e-9 * steps:
        raise CampaignError(f"{where}: duration_h = {hours:g} h is not a whole number (>= 1) "
                            f"of step_s = {dt_s:g} s steps")
    seed_value = _integer(head.get("seed", 0) if seed is None else seed, f"{where}: seed", 0)
    name = head.get("controller", DEFAULT_CONTROLLER) if controller is None else controller
    if name not in CONTROLLER_NAMES:
        raise CampaignError(f"{where}: controller = {name!r} is unknown: valid controllers "
                            f"are {', '.join(CONTROLLER_NAMES)}")
    isolated = head.get("isolation", True) if isolation is None else isolation
    if not isinstance(isolated, bool):
        raise CampaignError(f"{where}: isolation = {isolated!r} must be true or false")
    return Campaign(name=str(head.get("name", Path(path).stem)), seed=seed_value,
                    draws=n_draws, duration_s=duration_s, dt_s=dt_s, rows=tuple(parsed),
                    controller=name, isolation=isolated)


def _integer(value, what: str, minimum: int) -> int:
    """A whole number >= ``minimum`` (TOML ints, or floats with no fraction)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and not value.is_integer()) or value < minimum:
        raise CampaignError(f"{what} = {value!r} is not a whole number >= {minimum}")
    return int(value)


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise CampaignError(f"{what} = {value!r} is not a finite number")
    return float(value)


def plan(campaign: Campaign, chunk_size: int) -> list[Chunk]:
    """All chunks, in a fixed order."""
    chunks = []
    for group, segments in groups(campaign).items():
        total = sum(row.n_combinations * len(draws) for row, draws in segments)
        for start in range(0, total, chunk_size):
            chunks.append(Chunk(group, start, min(start + chunk_size, total)))
    return chunks


def run_chunk(chunk: Chunk, campaign: Campaign,
              normaliser_m: float) -> tuple[list[tuple], list[tuple]]:
    """Simulate one chunk (pure: the same arguments give the same rows anywhere).

    Returns
    -------
    (scenario rows, variability rows)
        One ``scenarios`` table row and one ``variability`` table row (``row,
        combo, draw`` and the factors of :data:`VARIABILITY_COLUMNS` [-], the
        scenario's draw before its faults) per scenario, in the same order.
    """
    from turbineshell.batch import simulate_batch
    from turbineshell.core.scenarios import run_batch, scenario_draws

    params, profile = campaign.plant()
    scenarios = resolve(groups(campaign)[chunk.group], chunk.start, chunk.stop)
    # drawn once: the batch runs them and the store records them
    bases = scenario_draws(campaign.seed, scenarios, params.n_zones)
    m = run_batch(params, profile, campaign.controller_parameters(params), scenarios,
                  campaign.seed, campaign.duration_s, campaign.dt_s, engine=simulate_batch,
                  bases=bases)
    pct = 100.0 / normaliser_m
    out, factors = [], []
    for i, (row, index, draw) in enumerate(scenarios):
        combo = row.combination(index)
        out.append((
            row.name, index, draw, ",".join(map(str, combo)), " ".join(row.fault_specs(combo)),
            float((m["mid_max_m"][i] - m["mid_min_m"][i]) * pct),
            float(m["mid_max_m"][i] * pct), float(m["mid_min_m"][i] * pct),
            float(m["abs_max_m"][i] * pct), float(m["abs_max_m"][i] * 1e3),
            int(m["relay_ops_total"][i]), int(m["relay_ops_max_zone"][i]),
            float(m["blanket_max_K"][i] - 273.15), float(m["heater_energy_J"][i] / 3.6e6),
            int(m["flagged_zones"][i]), int(m["false_alarms"][i]),
            None if np.isnan(m["first_detection_s"][i]) else
            float(m["first_detection_s"][i] / 3600.0),
        ))
        columns = variability_columns(bases[i])
        factors.append((row.name, index, draw, *(columns[c] for c in VARIABILITY_COLUMNS)))
    return out, factors


def nominal_uncontrolled_peak_m(duration_s: float, dt_s: float) -> float:
    """The normaliser: peak |deflection| of the nominal uncontrolled cooldown (>= 300 h).

    Cached under ``build/cache/`` keyed by the physics core's sources, the step and the
    duration (the value is a pure function of them; computing it is a ~1 s cooldown).
    """
    from turbineshell.core import preset
    from turbineshell.core.closed_loop import uncontrolled_peak_m

    duration_s = max(duration_s, 300 * 3600.0)
    path = _cache_dir() / f"normaliser-{_core_digest()}-{dt_s:g}s-{duration_s:g}s.txt"
    if path.is_file():
        return float(path.read_text())
    params, profile = preset()
    peak = uncontrolled_peak_m(params, profile, duration_s, dt_s)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(repr(peak))
        tmp.replace(path)  # atomic: concurrent campaigns never read half a file
    except OSError:
        pass  # a read-only checkout: just recompute next time
    return peak


def _cache_dir() -> Path:
    from orchestration.fmus import CACHE_DIR

    return CACHE_DIR


def _core_digest() -> str:
    import turbineshell.core as core
    from turbineshell.fmu.build import sources_hash

    return sources_hash([Path(core.__file__).parent])[:16]


class Store:
    """The campaign's SQLite file: one transaction per chunk, so a kill loses nothing done."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.db = sqlite3.connect(self.path, timeout=60)
        try:
            # a truncated, garbage or page-corrupted file is refused, never counted as done
            (verdict,) = self.db.execute("PRAGMA quick_check").fetchone()
            if verdict != "ok":
                raise sqlite3.DatabaseError(verdict)
            self.db.executescript(SCHEMA)
        except sqlite3.DatabaseError as err:
            self.db.close()
            raise CampaignError(f"{self.path} is not a usable campaign store ({err}): move it "
                                "away or use another --out folder") from None

    def meta(self, key: str) -> str | None:
        """The stored value of ``key``, or None."""
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return row[0] if row else None

    def bind(self, campaign: Campaign, normaliser_m: float) -> None:
        """Record the definition, or refuse to mix results of another definition."""
        definition = campaign.to_json()
        stored = self.meta("definition")
        if stored is not None and stored != definition:
            raise CampaignError(
                f"{self.path} holds results of a different campaign definition: use another "
                "--out folder (or delete it) to run this one")
        with self.db:
            self.db.execute("INSERT OR IGNORE INTO meta VALUES ('definition', ?)", (definition,))
            self.db.execute("INSERT OR IGNORE INTO meta VALUES ('normaliser_m', ?)",
                            (repr(normaliser_m),))

    def done(self) -> set[str]:
        """Ids of the chunks stored so far."""
        return {r[0] for r in self.db.execute("SELECT id FROM chunks")}

    def write(self, chunk: Chunk, rows: list[tuple], factors: list[tuple],
              seconds: float) -> None:
        """Store a chunk's scenario and variability rows (as run_chunk gives them)."""
        marks = ",".join("?" * (3 + len(VARIABILITY_COLUMNS)))
        with self.db:  # one transaction: the chunk, its scenarios and their draws, or nothing
            self.db.executemany(
                "INSERT OR REPLACE INTO scenarios VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)", rows)
            self.db.executemany(f"INSERT OR REPLACE INTO variability VALUES ({marks})", factors)
            self.db.execute("INSERT INTO chunks VALUES (?,?,?,?,?)",
                            (chunk.id, chunk.group, chunk.start, chunk.stop, seconds))

    def close(self) -> None:
        """Close the database."""
        self.db.close()


def stored_chunks(db_path: Path) -> list[tuple[str, int, int, float]]:
    """``(id, start, stop, seconds)`` of the chunks stored so far, read without locking
    (for watching a running campaign); empty while the file is missing, locked or new."""
    if not Path(db_path).exists():
        return []
    try:
        db = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=0.05)
        try:
            return db.execute("SELECT id, start, stop, seconds FROM chunks").fetchall()
        finally:
            db.close()
    except sqlite3.DatabaseError:  # locked, no such table yet, ...
        return []


def execute(campaign: Campaign, out_dir: Path, *, chunk_size: int = 2000,
            scheduler: str = "none", workers: int = 2, progress: bool = True,
            log=print) -> Path:
    """Run (or resume) a campaign into ``out_dir``; returns the SQLite path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with _folder_lock(out_dir):
        return _execute(campaign, out_dir, chunk_size, scheduler, workers, progress, log)


@contextlib.contextmanager
def _folder_lock(out_dir: Path):
    """Hold ``campaign.lock`` in ``out_dir`` for the run: a second campaign on the same
    folder is refused at once instead of racing the first one's chunks (released by the
    OS if the process dies, so a killed campaign still resumes)."""
    path = out_dir / "campaign.lock"
    handle = open(path, "a+")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            owner = handle.read().strip() or "another process"
            raise CampaignError(f"{out_dir} is in use by another campaign ({owner}): wait for "
                                "it or use another --out folder") from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()}")
        handle.flush()
        yield
    finally:
        handle.close()


def _execute(campaign, out_dir, chunk_size, scheduler, workers, progress, log) -> Path:
    store = Store(out_dir / "campaign.sqlite")
    try:
        stored = store.meta("normaliser_m")
        normaliser = float(stored) if stored else nominal_uncontrolled_peak_m(
            campaign.duration_s, campaign.dt_s)
        store.bind(campaign, normaliser)
        chunks = plan(campaign, chunk_size)
        done = store.done()
        todo = [c for c in chunks if c.id not in done]
        total = sum(c.size for c in chunks)
        left = sum(c.size for c in todo)
        if log:
            log(f"campaign {campaign.name!r}: {total} scenarios in {len(chunks)} chunks, "
                f"{left} to run ({len(chunks) - len(todo)} chunks already done)")
        bar = _bar(total, total - left, progress)
        args = (campaign, normaliser)
        try:
            if scheduler == "none":
                for chunk in todo:
                    rows, factors, seconds = _in_background(_timed_chunk, chunk, *args)
                    store.write(chunk, rows, factors, seconds)
                    bar.update(chunk.size)
            else:
                _run_dask(todo, args, store, bar, scheduler, workers)
        finally:
            bar.close()
        return store.path
    finally:
        store.close()


def _in_background(fn, *args):
    """``fn(*args)`` in a daemon thread while this one waits, so that a signal is
    handled within 0.1 s even during a long chunk (the compiled kernel releases the
    GIL). An interrupted chunk is abandoned, never stored; its thread dies with the
    process."""
    box = {}

    def target():
        try:
            box["result"] = fn(*args)
        except BaseException as err:  # noqa: BLE001 - re-raised in the waiting thread
            box["error"] = err

    worker = threading.Thread(target=target, name="campaign-chunk", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
    if "error" in box:
        raise box["error"]
    return box["result"]


def _kill_worker_processes() -> None:
    """Stop the local cluster's worker processes at once (an interrupt does not wait
    for their chunks, which are then simply absent from the store)."""
    import multiprocessing
    from multiprocessing import resource_tracker

    for child in multiprocessing.active_children():
        child.kill()
    # The resource tracker would outlive us and print a warning about the workers'
    # semaphores: stop it too, so an interrupt stays one line.
    tracker = getattr(resource_tracker, "_resource_tracker", None)
    pid = getattr(tracker, "_pid", None)
    if pid:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def _bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="cooldown", disable=not enabled,
                smoothing=0.05, desc="campaign")


#: A chunk is one long compiled loop: the workers' sampling profiler, GIL monitor,
#: event-loop ticks and frequent memory polls only wake the worker up to take CPU time
#: from it (the profiler and GIL monitor ~2 % of a 30 s chunk, measured).
_QUIET_WORKERS = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.tick.interval": "1s",
}


def _run_dask(todo, args, store, bar, scheduler, workers):
    from dask import config as dask_config
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    one_thread = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if scheduler == "local":
        # One BLAS thread per worker process: the workers inherit this environment
        # (set before they start); oversubscribed OpenBLAS threads spin and run
        # several times slower.
        saved = {k: os.environ.get(k) for k in one_thread}
        os.environ.update(one_thread)
        try:
            with dask_config.set({"distributed.nanny.pre-spawn-environ": one_thread,
                                  **_QUIET_WORKERS}):
                # memory_limit=0: no memory monitor polling the workers (a chunk's
                # memory is bounded: ~0.26 GB per worker for 3,000 scenarios). Each
                # worker loads the compiled kernel from numba's cache at its first
                # chunk (on a machine's first campaign both compile it, side by side).
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                       processes=True, dashboard_address=None, memory_limit=0)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        started = {}
        futures = []
        for chunk in todo:
            fut = client.submit(_timed_chunk, chunk, *args, pure=False)
            started[fut.key] = chunk
            futures.append(fut)
        for fut in as_completed(futures):
            rows, factors, seconds = fut.result()
            chunk = started[fut.key]
            store.write(chunk, rows, factors, seconds)
            bar.update(chunk.size)
    except Interrupted:
        if cluster is not None:
            _kill_worker_processes()  # no clean shutdown: it waits for running chunks
        else:
            client.close(timeout=1)  # a remote cluster's workers are not ours to kill
        raise
    except BaseException:
        _close_dask(client, cluster)
        raise
    _close_dask(client, cluster)


def _close_dask(client, cluster) -> None:
    client.close()
    if cluster is not None:
        cluster.close()


def _timed_chunk(chunk, *args):
    t0 = time.perf_counter()
    rows, factors = run_chunk(chunk, *args)
    return rows, factors, time.perf_counter() - t0


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``campaign.py`` (run, report, compare)."""
    parser = argparse.ArgumentParser(
        prog="campaign.py",
        description="Brute-force fault-tolerance campaign: every combination of faults under "
                    "component variability, simulated in batches on the physics core.",
        epilog="exit status: 0 done, 2 bad arguments or campaign file, 130 interrupted "
               "(run again to resume)",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run or resume a campaign")
    run.add_argument("definition", type=Path, help="campaign TOML file, e.g. campaigns/paper.toml")
    run.add_argument("--out", type=Path, default=None,
                     help="results folder (default results/campaign-<name>-<controller>[-no-"
                          "isolation]); resumes if present")
    run.add_argument("--chunk-size", type=_positive, default=2000,
                     help="scenarios per batch (default 2000)")
    run.add_argument("--scheduler", default="none",
                     help="none (this process, default), local (Dask local cluster) or a "
                          "Dask scheduler address tcp://HOST:PORT")
    run.add_argument("--workers", type=_positive, default=2, help="local cluster workers")
    run.add_argument("--draws", type=_non_negative, default=None,
                     help="override the variability draws of every row (0: nominal only)")
    run.add_argument("--seed", type=_non_negative, default=None,
                     help="override the campaign seed (a whole number >= 0)")
    run.add_argument("--rows", default=None, help="comma-separated row names to run")
    run.add_argument("--controller", default=None, choices=("robust", "paper"),
                     help="controller (default: the file's, else robust)")
    run.add_argument("--no-isolation", dest="isolation", action="store_const", const=False,
                     default=None, help="plant without the per-zone isolation contactors "
                                        "(the paper's hardware)")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument("--no-report", action="store_true", help="skip the figure and tables")
    rep = sub.add_parser("report", help="PDF figure and Table 1 from a results folder")
    rep.add_argument("folder", type=Path)
    cmp_ = sub.add_parser("compare", help="Table 1 and Figure 8 of several results folders "
                                          "side by side")
    cmp_.add_argument("folders", type=Path, nargs="+")
    cmp_.add_argument("--out", type=Path, default=Path("docs/campaign"),
                      help="where compare.md and figure8_compare.png go (default docs/campaign)")
    return parser


def _positive(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return int(text)


def _non_negative(text: str) -> int:
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 0")
    return int(text)


def main(argv=None) -> int:
    """Parse and run a command; returns the exit status. SIGINT and SIGTERM stop it
    within a second (130, 143), keeping every chunk stored so far."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with stop_on_signals():
        return _command(parser, args)


def _command(parser, args) -> int:
    from orchestration import campaign_report

    try:
        if args.command == "compare":
            for folder in args.folders:
                if not (folder / "campaign.sqlite").is_file():
                    raise CampaignError(f"{folder} has no campaign.sqlite")
            for path in campaign_report.compare(args.folders, args.out):
                print(path)
            return EXIT_OK
        if args.command == "report":
            if not (args.folder / "campaign.sqlite").is_file():
                raise CampaignError(f"{args.folder} has no campaign.sqlite")
            store = Store(args.folder / "campaign.sqlite")
            try:
                if store.meta("definition") is None:
                    raise CampaignError(f"{args.folder}/campaign.sqlite holds no campaign yet "
                                        "(a run stopped before its first chunk)")
            finally:
                store.close()
            for path in campaign_report.report(args.folder):
                print(path)
            return EXIT_OK
        if args.scheduler not in ("none", "local") and not args.scheduler.startswith("tcp://"):
            raise CampaignError(f"--scheduler {args.scheduler!r}: use none, local or "
                                "tcp://HOST:PORT")
        rows = args.rows.split(",") if args.rows else None
        campaign = load_campaign(args.definition, draws=args.draws, seed=args.seed, rows=rows,
                                 controller=args.controller, isolation=args.isolation)
        out = args.out or Path("results") / f"campaign-{campaign.name}-{campaign.controller}" \
            f"{'' if campaign.isolation else '-no-isolation'}"
        t0 = time.perf_counter()
        execute(campaign, out, chunk_size=args.chunk_size, scheduler=args.scheduler,
                workers=args.workers, progress=not args.no_progress)
        elapsed = time.perf_counter() - t0
        print(f"done in {elapsed:.1f} s: {out / 'campaign.sqlite'}")
        if not args.no_report:
            for path in campaign_report.report(out):
                print(path)
    except CampaignError as err:
        parser.print_usage(sys.stderr)
        print(f"campaign.py: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except Interrupted as stop:
        print(f"campaign.py: interrupted by {stop.name}; the chunks stored so far are kept, "
              "run the same command again to resume", file=sys.stderr)
        return stop.status
    return EXIT_OK


def console_main() -> None:
    """Entry point of ``turbineshell-campaign``: :func:`main`, then leave at once
    (:func:`orchestration.fmi.exit_now`): an interrupted chunk's thread is not waited for."""
    from orchestration.fmi import exit_now

    exit_now(main())


if __name__ == "__main__":
    console_main()

