"""The closed loop's wiring: which FMU output feeds which FMU input.

:class:`Link`: one run of scalar connections output -> input between two of the
declared FMUs (:mod:`turbineshell.fmu.interface`); :data:`LINKS`: the closed loop, what
the Gauss-Seidel master exchanges (``orchestration/cosim/master.py``), what the OSP-IS
configuration and the SSD connect and the docs' wiring table shows
(``orchestration/interop/systems.py``, ``interface_tables.py``); :func:`connections`
expands them to one entry per scalar, resolved in the model descriptions
(:mod:`turbineshell.fmu.descriptions`), :func:`links` and :func:`readers` select from
them.

Not bundled into the FMUs: the slaves do not know what they are wired to.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from turbineshell.fmu.descriptions import variable, variables
from turbineshell.fmu.interface import (
    ELEMENTS,
    END_CELLS,
    N_PER_HALF,
    STATIONS,
    ZONES,
    PortGroup,
)

if TYPE_CHECKING:
    from fmpy.model_description import ModelVariable


@dataclass(frozen=True)
class Link:
    """Output ``start_group`` of element ``start`` at ``start_indices`` feeds input
    ``end_group`` of element ``end`` at ``end_indices`` (pairwise)."""

    start: str
    start_group: str
    start_indices: tuple
    end: str
    end_group: str
    end_indices: tuple
    note: str

    def source(self) -> PortGroup:
        """The output group the link starts from."""
        return ELEMENTS[self.start][self.start_group]

    def target(self) -> PortGroup:
        """The input group the link ends in."""
        return ELEMENTS[self.end][self.end_group]

    def variables(self) -> list[tuple[ModelVariable, ModelVariable]]:
        """``(output, input)`` model variables of every scalar connection, in order."""
        return [(variable(self.start, a), variable(self.end, b))
                for a, b in zip(self.source().names(self.start_indices),
                                self.target().names(self.end_indices), strict=True)]

    @property
    def type(self) -> str:
        """The FMI type of the link's variables (both ends have it)."""
        return variables(self.start, self.start_group)[0].type

    def pairs(self) -> list[tuple[str, str]]:
        """``(output name, input name)`` of every scalar connection, in order."""
        return [(a.name, b.name) for a, b in self.variables()]


def _link(start, start_group, end, end_group, note, start_indices=ZONES, end_indices=None):
    start_indices = tuple(start_indices)
    end_indices = start_indices if end_indices is None else tuple(end_indices)
    return Link(start, start_group, start_indices, end, end_group, end_indices, note)


_UPPER_ZONES, _LOWER_ZONES = ZONES[:N_PER_HALF], ZONES[N_PER_HALF:]

#: The closed loop (output -> input), in the order the OSP-IS configuration and the SSD
#: list it; the Gauss-Seidel master's exchange within a step is
#: plant -> estimator -> controller -> plant (``orchestration/cosim/master.py``).
LINKS: tuple[Link, ...] = (
    _link("plant", "T_zone", "estimator", "T_upper",
          "upper-half thermocouples (zones 1-10) -> estimator upper nodes 1-10",
          _UPPER_ZONES, STATIONS),
    _link("plant", "T_zone", "estimator", "T_lower",
          "lower-half thermocouples (zones 11-20) -> estimator lower nodes 1-10",
          _LOWER_ZONES, STATIONS),
    _link("estimator", "y_station", "controller", "y_est",
          "deflection estimate at the zone stations -> outer loop", STATIONS),
    _link("plant", "T_zone", "controller", "T_zone",
          "zone thermocouples -> relays, outer loop, thermocouple check"),
    _link("plant", "P_heater", "controller", "P_heater",
          "heater power feedback -> heater-fault detection (accommodation)"),
    _link("controller", "heater_cmd", "plant", "heater_cmd",
          "relay commands -> heaters"),
    _link("plant", "T_blanket", "controller", "T_blanket",
          "blanket thermocouples -> over-temperature cutout"),
    _link("controller", "isolate", "plant", "isolate",
          "isolation-contactor commands -> contactors (with the plant's isolation_contactors)"),
    _link("plant", "T_end", "controller", "T_end",
          "end-cell thermocouples -> the deflection estimate's end cells (with the "
          "controller's end_cell_thermocouples)", END_CELLS),
    _link("plant", "T_zone", "controller", "T_zone2",
          "the zones' temperatures -> the second elements of duplex thermocouples (with the "
          "controller's duplex_thermocouples; each element through its own faults)"),
)


def connections() -> list[tuple[str, str, str, str, str]]:
    """``(start element, output, end element, input, type)`` of every scalar connection,
    resolved in the model descriptions."""
    return [(link.start, a.name, link.end, b.name, a.type)
            for link in LINKS for a, b in link.variables()]


def links(start: str, start_group: str, end: str) -> list[Link]:
    """The links from ``start_group`` of ``start`` into element ``end``, in order."""
    return [link for link in LINKS
            if (link.start, link.start_group, link.end) == (start, start_group, end)]


def readers(start: str, name: str) -> list[tuple[str, str]]:
    """``(element, input)`` of every input the output ``name`` of ``start`` feeds."""
    return [(end, b) for s, a, end, b, _ in connections() if (s, a) == (start, name)]
