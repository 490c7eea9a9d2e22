"""Numpy-only physics core: parameters, shell thermal model, deflection model.

Nothing in this package imports pythonfmu, fmpy, argparse or logging: the FMU
slaves, the orchestration and the batch campaign all call this same code.
"""

from .deflection import BeamGeometry, DeflectionModel
from .parameters import (
    PRESETS,
    HotShutdownProfile,
    PlantConditions,
    ShellParameters,
    preset,
    station_of,
    zone_of,
)
from .thermal import StateLayout, ThermalModel

__all__ = [
    "PRESETS",
    "BeamGeometry",
    "DeflectionModel",
    "HotShutdownProfile",
    "PlantConditions",
    "ShellParameters",
    "StateLayout",
    "ThermalModel",
    "preset",
    "station_of",
    "zone_of",
]
