"""The brute-force fault-tolerance campaign (the paper's Section V): run, resume, report.

    turbineshell-campaign run campaigns/paper.toml [--out DIR] [--scheduler local]
    turbineshell-campaign report DIR

A campaign is a TOML file (``campaigns/paper.toml`` is the paper's study):
``[campaign]`` with ``name``, ``seed``, ``draws``, ``duration_h``, ``step_s``,
``controller``, ``isolation``, ``end_cell_thermocouples`` (true: the controller
reads thermocouples on the four end cells; part of the store's definition),
``duplex_thermocouples`` (a second element in each zone, the same way), ``noise_K`` and
``resolution_K``, and
one ``[[row]]`` per line of the paper's Table 1 (``name``, ``kind``, ``k``,
``factor``, ``draws``, ``paper_pct``; see :class:`turbineshell.scenarios.StudyRow`).

The work is cut into chunks, each simulated as one batch by the physics
core, the same closed loop the FMU co-simulation runs. Every scenario
``(row, combination, draw)`` has its own component-variability draw, seeded
by the campaign seed, its faults (kind, k, factor, combination; not the row
name) and the draw number (:func:`turbineshell.scenarios.scenario_key`),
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
(default) runs in this process. A remote scheduler is contacted before anything
else: a malformed address, or one where no Dask scheduler answers within
``SCHEDULER_TIMEOUT_S`` (5 s), is refused with one line (exit 2).

Limits (:mod:`orchestration.campaign.definition`, checked when the file is loaded,
from counts, before anything is enumerated): ``MAX_SCENARIOS`` (1,000,000) per
campaign, ``MAX_ROW_SCENARIOS`` (250,000) per row, ``MAX_DURATION_H`` (3,000 h),
``MAX_STEPS`` (1,200,000 steps of a run, the normaliser's >= 300 h cooldown
included) and ``MAX_CHUNK_SIZE`` (50,000, ``--chunk-size``).

``report`` (and ``run``'s own report) of an incomplete store, a campaign killed
or still running, writes the tables and figure from the scenarios stored, marks
every row that lacks some (``10 of 190 (partial)``), warns in one line naming
them and exits 5. Report files are written atomically.

Exit status: 0 done, 2 bad arguments, campaign file or limit, damaged store, output
folder that cannot be created, malformed or unreachable scheduler, 5 report written
from an incomplete store, 130 interrupted by Ctrl-C (SIGINT), 143 by SIGTERM
(resumable: a chunk is stored whole or not at all).
"""

from orchestration.campaign.definition import (
    MAX_CHUNK_SIZE,
    MAX_DURATION_H,
    MAX_ROW_SCENARIOS,
    MAX_SCENARIOS,
    MAX_STEPS,
    Campaign,
    CampaignError,
    Chunk,
    groups,
    load_campaign,
    plan,
    resolve,
)
from orchestration.campaign.scheduler import execute, nominal_uncontrolled_peak_m, run_chunk
from orchestration.campaign.store import VARIABILITY_COLUMNS, Store, stored_chunks

__all__ = [
    "MAX_CHUNK_SIZE", "MAX_DURATION_H", "MAX_ROW_SCENARIOS", "MAX_SCENARIOS", "MAX_STEPS",
    "Campaign", "CampaignError", "Chunk", "Store", "VARIABILITY_COLUMNS", "execute", "groups",
    "load_campaign", "nominal_uncontrolled_peak_m", "plan", "resolve", "run_chunk",
    "stored_chunks",
]
