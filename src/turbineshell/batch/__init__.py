"""Compiled batch engine of the closed loop, for studies with a system per run.

:func:`turbineshell.core.closed_loop.simulate` steps a batch with numpy array
operations across the runs. That is fast when the runs share one discretised
system (one dense product per step), but a study in which every scenario has
its own component-variability draw has one ``(45 x 66)`` step matrix *per run*
(24 KB): stepping them all per step streams every matrix through memory at
every step, and numpy's per-call overhead on small arrays dominates.

This module runs the *same* loop run by run, with each run's matrices held in
the core's L1 cache for all of its steps, in a kernel compiled with numba. A
step is one register-blocked product ``[Phi | gamma] [T; 1]`` written over the
state in place, with the rows of ``Gamma`` of the heaters that are on added to
the sums while they are still in registers (the list of those heaters is
rebuilt only when a relay switches), and one small product for the outer-loop
correction and the true deflection; the layout's sizes are compiled in as
constants. Everything physical comes from the core: the step matrices
(:meth:`ThermalModel.step_matrices`, exact zero-order hold), the deflection maps
(:class:`~turbineshell.core.deflection.DeflectionModel`), the controller's
sample and the thermocouple test (:mod:`turbineshell.core.sample`, the very functions
the controller FMU runs, compiled here with the rules of :mod:`turbineshell.core.rules`
and inlined into the kernel), the fault masks. Only the stepping loop and the
observer's products are written again, and
``tests/test_batch.py`` checks it against :func:`simulate` (identical heater
switching, temperatures within 1e-9 K) and, through the campaign tests,
against the FMU co-simulation. Systems are built and stepped
:data:`RUNS_PER_PASS` runs at a time, which bounds the memory of any batch.

Order within step ``k``, as in :mod:`turbineshell.core.closed_loop`: read the
zone temperatures; the true deflection (statistics); at controller samples
the outer-loop correction, the references and the relays; the effective
heater inputs ``(cmd & pass) | on``; the exact step.

Faults set in at their onsets, as in the loop and the FMU master: a run is cut
into stretches (:meth:`~turbineshell.faults.FaultSchedule.segments`) over which its
plant and its forced inputs stay the same, each stretch its own system; at a
stretch's first step, before anything else of that step, the kernel takes the next
system and input masks.
"""

from .codegen import (
    EXACT_OUT_ROWS,
    EXACT_STEP_ROWS,
    OUT_BLOCK,
    STEP_BLOCK,
    generated_products,
    product_source,
    step_source,
)
from .engine import RUNS_PER_PASS, BatchRecord, simulate_batch

__all__ = ["EXACT_OUT_ROWS", "EXACT_STEP_ROWS", "OUT_BLOCK", "RUNS_PER_PASS", "STEP_BLOCK",
           "BatchRecord", "generated_products", "product_source", "simulate_batch",
           "step_source"]
