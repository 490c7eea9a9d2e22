"""Running a campaign: chunks simulated by the compiled kernel, in this process (a
background thread, so a signal is answered at once) or on a Dask cluster, stored as
they finish; the normaliser of every deflection."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np

from orchestration.campaign.definition import Campaign, Chunk, groups, plan, resolve
from orchestration.campaign.store import VARIABILITY_COLUMNS, Store, folder_lock, scenario_row
from orchestration.case.baseline import uncontrolled_baseline
from orchestration.process import Interrupted
from turbineshell.scenarios import variability_columns

__all__ = ["execute", "nominal_uncontrolled_peak_m", "run_chunk"]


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
    from turbineshell.scenarios import run_batch, scenario_draws

    params, profile = campaign.plant()
    scenarios = resolve(groups(campaign)[chunk.group], chunk.start, chunk.stop)
    # drawn once: the batch runs them and the store records them
    bases = scenario_draws(campaign.seed, scenarios, params.n_zones)
    combos = [row.combination(index) for row, index, _ in scenarios]  # unranked once
    m = run_batch(params, profile, campaign.controller_parameters(params), scenarios,
                  campaign.seed, campaign.duration_s, campaign.dt_s, engine=simulate_batch,
                  bases=bases, combos=combos)
    pct = 100.0 / normaliser_m
    out, factors = [], []
    for i, ((row, index, draw), combo) in enumerate(zip(scenarios, combos, strict=True)):
        out.append(scenario_row({
            "row": row.name, "combo": index, "draw": draw, "zones": ",".join(map(str, combo)),
            "faults": " ".join(row.fault_specs(combo)),
            "peak_to_peak_pct": float((m["mid_max_m"][i] - m["mid_min_m"][i]) * pct),
            "mid_max_pct": float(m["mid_max_m"][i] * pct),
            "mid_min_pct": float(m["mid_min_m"][i] * pct),
            "max_abs_deflection_pct": float(m["abs_max_m"][i] * pct),
            "max_deflection_mm": float(m["abs_max_m"][i] * 1e3),
            "relay_ops_total": int(m["relay_operations_total"][i]),
            "relay_ops_max_zone": int(m["relay_operations_max_zone"][i]),
            "blanket_max_degC": float(m["blanket_max_K"][i] - 273.15),
            "heater_energy_kWh": float(m["heater_energy_J"][i] / 3.6e6),
            "flagged_zones": int(m["flagged_zones"][i]),
            "false_alarms": int(m["false_alarms"][i]),
            "first_detection_h": None if np.isnan(m["first_detection_s"][i]) else
            float(m["first_detection_s"][i] / 3600.0),
            "tc_flagged": int(m["tc_flagged"][i]),
            "tc_false_alarms": int(m["tc_false_alarms"][i]),
            "tc_missed": int(m["tc_missed"][i]),
            "tc_first_detection_h": None if np.isnan(m["tc_first_detection_s"][i]) else
            float(m["tc_first_detection_s"][i] / 3600.0),
        }))
        columns = variability_columns(bases[i])
        factors.append((row.name, index, draw, *(columns[c] for c in VARIABILITY_COLUMNS)))
    return out, factors


def nominal_uncontrolled_peak_m(duration_s: float, dt_s: float) -> float:
    """The normaliser: peak |deflection| of the nominal uncontrolled cooldown (>= 300 h),
    the same number ``run.py``, the figures and Table 1 divide by
    (:func:`orchestration.case.baseline.uncontrolled_baseline`, cached)."""
    return uncontrolled_baseline(dt_s, duration_s).peak_m


def execute(campaign: Campaign, out_dir: Path, *, chunk_size: int = 2000,
            scheduler: str = "none", workers: int = 2, progress: bool = True,
            log=print) -> Path:
    """Run (or resume) a campaign into ``out_dir``; returns the SQLite path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with folder_lock(out_dir):
        return _execute(campaign, out_dir, chunk_size, scheduler, workers, progress, log)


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
