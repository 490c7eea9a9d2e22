"""Controllability and observability of the linear plant: Gramians, the heating zones'
authority over the mid-span deflection and the minimal viable thermocouple set.

    python -m orchestration.analysis.observability [--out docs] [--bound-K 2] [--q-K 0.01]
        [--r-K 0.5] [--sample-period-s 60] [--draws 10]

writes ``observability.md`` and the folder ``observability/`` (figures and CSVs) into
``--out`` and prints the headline numbers.

The plant is the core's linear thermal network for the nominal plant
(:func:`turbineshell.core.thermal.continuous_system`), its 45 temperature states (the two
energy accumulators dropped: they are integrators, not part of the thermal dynamics),
the 20 heaters as inputs (one column each, 0/1, rated power included), and two outputs:
the mid-span deflection ``y = c x`` (the mid-span row of the deflection model's node map
on the upper-minus-lower shell node temperatures) and the 20 zone thermocouples.

1. **Gramians** (python-control with slycot when installed, else scipy's Lyapunov
   solvers): the controllability Gramian of each heater, the output energy
   ``c W_c c^T`` of each heater on the mid-span deflection (its squared H2 norm), the
   Hankel singular values of the heater-to-mid-span system, the observability Gramian
   of the thermocouples and of sensor subsets.
2. **Zone authority** over the mid-span deflection: the steady-state gain
   ``-c A^-1 b_z`` of each heater, the deflection after one and ten hours with the
   heater on, the H2 norm; the ranking; and what a layout with fewer stations would
   keep (a station dropped, two adjacent stations sharing one relay).
3. **Minimal viable sensor set**: the observer of :mod:`turbineshell.core.observer`
   with a subset ``S`` of the thermocouples (:func:`~turbineshell.core.observer.kalman_gain`,
   same ``q``, ``r`` and sample period) has the steady prior covariance ``P_S``; its
   *worst steady error* is the largest zone-temperature standard deviation,
   ``sqrt(max diag C P_S C^T)`` over all 20 zones [K]. Greedy backward elimination
   (drop the sensor whose loss raises the worst error least, while within the bound),
   a one-for-one swap check of the final set, and an exhaustive search one size smaller
   when that is affordable. The same elimination is repeated with a second criterion that
   does not rest on the white-noise model: the worst zone-temperature error of the
   nominal observer over a 300 h cooldown on plants drawn with the campaign's component
   variability (:func:`turbineshell.scenarios.variability`), the heater sequence of the
   nominal robust-controller cooldown replayed on each.
4. **Single sensor loss**: the worst error with each thermocouple dropped from the full
   set (the analytical redundancy the thermocouple check relies on).

Exit status 0, 2 on bad arguments.

The package: :mod:`.maths` (the linear plant, Gramians, Hankel singular values, the
observer's covariance), :mod:`.study` (the computations, :func:`run_study`),
:mod:`.figures` and :mod:`.report` (the page, its figures and CSVs) and :mod:`.cli` (the
command, also ``python -m orchestration.analysis.observability``).
"""

import os

# The study's matrices are 45 x 45: BLAS threads only add contention (a DARE takes ~8 ms
# on one thread, up to 20x longer with threads on a loaded machine). Effective when this
# package is the command (numpy not yet imported); an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from .cli import EXIT_OK, EXIT_USAGE, main  # noqa: E402
from .maths import (  # noqa: E402
    HAVE_SLYCOT,
    Q_K,
    R_K,
    SAMPLE_PERIOD_S,
    LinearPlant,
    control,
    covariance_errors,
    dc_gain,
    deflection_rows,
    discretise,
    gramian,
    hankel_singular_values,
    linear_plant,
    lyapunov_residual,
    observability_measures,
    prior_covariance,
    step_response_at,
)
from .report import FOLDER, MD_NAME, page, write  # noqa: E402
from .study import (  # noqa: E402
    BOUND_K,
    DRAWS,
    DT_S,
    DURATION_S,
    EXHAUSTIVE_MAX,
    HSV_TOLERANCE,
    Q_SWEEP_K,
    SEED,
    Elimination,
    backward_elimination,
    covariance_criterion,
    exhaustive_best,
    layout_study,
    mismatch_criterion,
    model_mismatch,
    replayed_heaters,
    run_study,
    sensor_checks,
    swap_check,
    uncontrolled_peak_profile,
    zone_authority,
    zone_label,
    zones_1,
)

__all__ = [
    "BOUND_K", "DRAWS", "DT_S", "DURATION_S", "EXHAUSTIVE_MAX", "EXIT_OK", "EXIT_USAGE",
    "FOLDER", "HAVE_SLYCOT", "HSV_TOLERANCE", "MD_NAME", "Q_K", "Q_SWEEP_K", "R_K",
    "SAMPLE_PERIOD_S", "SEED", "Elimination", "LinearPlant", "backward_elimination",
    "control", "covariance_criterion", "covariance_errors", "dc_gain", "deflection_rows",
    "discretise", "exhaustive_best", "gramian", "hankel_singular_values", "layout_study",
    "linear_plant", "lyapunov_residual", "main", "mismatch_criterion", "model_mismatch",
    "observability_measures", "page", "prior_covariance", "replayed_heaters", "run_study",
    "sensor_checks", "step_response_at", "swap_check", "uncontrolled_peak_profile", "write",
    "zone_authority", "zone_label", "zones_1",
]
