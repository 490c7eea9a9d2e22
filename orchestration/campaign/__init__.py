"""The brute-force fault-tolerance campaign (the paper's Section V): run, resume, report.

    turbineshell-campaign run campaigns/paper.toml [--out DIR] [--scheduler local]
    turbineshell-campaign report DIR

A campaign is a TOML file (``campaigns/paper.toml`` is the paper's study):
``[campaign]`` with ``name``, ``seed``, ``draws``, ``duration_h``, ``step_s``,
and one ``[[row]]`` per line of the paper's Table 1 (``name``, ``kind``, ``k``,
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
(default) runs in this process.

Exit status: 0 done, 2 bad arguments or campaign file, 130 interrupted by Ctrl-C
(SIGINT), 143 by SIGTERM (resumable: a chunk is stored whole or not at all).
"""

from orchestration.campaign.definition import (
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
    "Campaign", "CampaignError", "Chunk", "Store", "VARIABILITY_COLUMNS", "execute", "groups",
    "load_campaign", "nominal_uncontrolled_peak_m", "plan", "resolve", "run_chunk",
    "stored_chunks",
]
