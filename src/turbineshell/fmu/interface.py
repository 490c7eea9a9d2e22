"""Interface constants shared by the three FMU slaves (zone counts, ranges, labels)."""

from __future__ import annotations

from turbineshell.core.parameters import station_of

N_PER_HALF = 10
N_ZONES = 2 * N_PER_HALF
ZONES = range(1, N_ZONES + 1)
STATIONS = range(1, N_PER_HALF + 1)
NODES = range(N_PER_HALF + 2)
#: Accepted shell temperatures at FMU inputs [K]: outside is a sensor or wiring fault.
T_RANGE_K = (200.0, 1500.0)
#: Accepted blanket temperatures at the controller's cutout inputs [K]: wider, because a
#: blanket behind an air gap whose heater is never cut out (the paper's controller)
#: reaches about 2300 K in this model; outside is a sensor or wiring fault.
T_BLANKET_RANGE_K = (200.0, 4000.0)
#: Controller parameters registered tunable that may not change once a run has started
#: (the sample clock and the observer are set up at initialisation).
FIXED_DURING_RUN = ("sample_period_s", "observer_process_noise_K", "observer_sensor_noise_K",
                    "observer_disturbance_K")


def zone_label(z: int) -> str:
    """``'zone 17 (lower half, station 7 from the turbine end)'``."""
    half, station = station_of(z, N_PER_HALF)
    return f"zone {z} ({half} half, station {station} from the turbine end)"


def zone_vector(slave, add, prefix: str, template: str, *args, **kwargs) -> slice:
    """Register ``prefix_1 .. prefix_20`` on ``slave`` with ``add`` (e.g. its
    ``add_output_real``, or a lambda around ``add_parameter_*``).

    ``template`` is the description with ``{zone}`` for :func:`zone_label`;
    other arguments go to ``add``. Returns the slice of value references.
    """
    return slave.add_vector(add, [f"{prefix}_{z}" for z in ZONES],
                            [template.format(zone=zone_label(z)) for z in ZONES], *args,
                            **kwargs)
