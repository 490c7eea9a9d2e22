"""The project's one fault model, by concept:

- :mod:`turbineshell.faults.grammar`: the fault grammar (``KIND:ARGS[@ONSET]``; parse,
  format, help, error excerpts);
- :mod:`turbineshell.faults.kinds`: the registry of kinds (:data:`FAULT_KINDS`): how each
  acts on the plant and which overrides realise it;
- :mod:`turbineshell.faults.schedule`: the fault schedule, a fault list compiled once for
  a run's step into what the FMU master, the in-process loop and the campaign's kernel
  consume (:func:`compile_schedule`).

The campaign's row kinds (``STUDY_KINDS``) and their expected latches are the
campaign's (:mod:`turbineshell.scenarios`). The names below are re-exported so that
``from turbineshell.faults import ...`` keeps working.
"""

from .grammar import (
    EXCERPT_CHARS,
    FaultSpecError,
    excerpt,
    format_fault,
    grammar_help,
    make_fault,
    parse_fault,
    parse_faults,
    parse_time,
)
from .kinds import (
    AIRGAP_DEFAULT,
    CONTACT_RANGE,
    FACTOR_RANGE,
    FAULT_KINDS,
    INPUT_FIELD,
    N_ZONES,
    SENSOR_FIELD,
    SENSOR_KINDS,
    Fault,
    FaultKind,
    InputOverride,
    ParameterOverride,
    SensorOverride,
)
from .schedule import (
    BatchColumns,
    FaultSchedule,
    apply_faults,
    batch_columns,
    compile_schedule,
    forced_inputs,
    onset_step,
    plant_fmu_parameters,
    sensor_faults,
    to_core,
)

__all__ = [
    "AIRGAP_DEFAULT", "BatchColumns", "CONTACT_RANGE", "EXCERPT_CHARS", "FACTOR_RANGE",
    "FAULT_KINDS", "Fault", "FaultKind", "FaultSchedule", "FaultSpecError", "INPUT_FIELD",
    "InputOverride", "N_ZONES", "ParameterOverride", "SENSOR_FIELD", "SENSOR_KINDS",
    "SensorOverride", "apply_faults", "batch_columns", "compile_schedule", "excerpt",
    "forced_inputs", "format_fault", "grammar_help", "make_fault", "onset_step",
    "parse_fault", "parse_faults", "parse_time", "plant_fmu_parameters", "sensor_faults",
    "to_core",
]
