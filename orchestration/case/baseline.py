"""The nominal uncontrolled cooldown: the normaliser of every deflection.

Every deflection in a run's summary, a figure, Table 1 or a campaign is a
percentage of the peak |deflection| (all stations, all times) of the *nominal
uncontrolled* cooldown at the same step, over at least 300 h. It is computed in
one way for all of them: by the physics core (the same code the FMUs run; the
FMU co-simulation of it agrees to a relative 4e-13), and cached under
``build/cache/`` keyed by the core's sources, the step and the duration, so a
changed core never reads a stale value.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestration.interop.fmus import CACHE_DIR
from turbineshell.files import replaced_atomically

__all__ = ["BASELINE_HOURS", "Baseline", "core_digest", "uncontrolled_baseline"]

#: The shortest baseline [h]: a shorter run is normalised by the full cooldown's peak.
BASELINE_HOURS = 300.0


@dataclass(frozen=True)
class Baseline:
    """The nominal uncontrolled cooldown, as the normalisation and the figures use it."""

    time_s: np.ndarray
    """Record times [s], every step."""
    mid_m: np.ndarray
    """Mid-span deflection [m] at ``time_s`` (positive: the shell bows upwards)."""
    peak_m: float
    """Peak |deflection| over all stations and times [m]: the normaliser."""
    ppk_m: float
    """Mid-span peak-to-peak deflection [m]."""
    path: Path | None
    """The cache file it was read from or written to (None if it could not be written)."""


def core_digest() -> str:
    """A digest of the physics core's sources: the cache key of everything it computes."""
    import turbineshell.core as core
    from turbineshell.fmu.build import sources_hash

    return sources_hash([Path(core.__file__).parent])[:16]


def uncontrolled_baseline(dt_s: float, duration_s: float, log=None,
                          cache_dir: Path | None = None) -> Baseline:
    """The nominal uncontrolled cooldown at step ``dt_s`` [s], over ``duration_s`` [s]
    or 300 h if longer, read from the cache or computed (about 1 s) and cached."""
    hours = max(BASELINE_HOURS, duration_s / 3600.0)
    folder = CACHE_DIR if cache_dir is None else Path(cache_dir)
    path = folder / f"baseline-core-{core_digest()}-{dt_s:g}s-{hours:g}h.npz"
    if path.is_file():
        with np.load(path) as data:
            return Baseline(data["time_s"], data["mid_m"], float(data["peak_m"]),
                            float(data["ppk_m"]), path)
    if log:
        log(f"computing the uncontrolled baseline ({hours:g} h, cached in {folder}) ...")
    base = _computed(dt_s, hours * 3600.0)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with replaced_atomically(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, time_s=base.time_s, mid_m=base.mid_m, peak_m=base.peak_m,
                     ppk_m=base.ppk_m)  # a file object: savez would append ".npz" to a name
    except OSError:
        return base  # a read-only checkout: recompute next time
    return Baseline(base.time_s, base.mid_m, base.peak_m, base.ppk_m, path)


def _computed(dt_s: float, duration_s: float) -> Baseline:
    from turbineshell.core import preset
    from turbineshell.core.closed_loop import simulate
    from turbineshell.core.controller import MODE_OFF, ControllerParameters

    params, profile = preset()
    summary, traj = simulate(params, profile, ControllerParameters(mode=MODE_OFF),
                             duration_s=duration_s, dt_s=dt_s, record_every=1)
    mid = traj.deflection_m[:, -1, 0]
    return Baseline(traj.time_s, mid, float(summary.abs_max_m[0]),
                    float(summary.mid_max_m[0] - summary.mid_min_m[0]), None)
