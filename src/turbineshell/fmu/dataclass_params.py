"""Expose the scalar fields of a core parameter dataclass as FMU parameters.

The unit of each field is read from its SI suffix (``_K``, ``_W_per_K`` ...), so
the FMU interface and the core share one naming convention and one set of
defaults; the dataclass itself validates the values at initialisation. The
declaration of the FMUs' variables (:mod:`turbineshell.fmu.interface`) takes one
parameter per field from :func:`scalar_field_specs`; a slave reads them back with
:func:`read_scalar_fields`.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable

#: Field-name suffix -> unit string, longest suffix first.
_SUFFIX_UNITS = (
    ("_J_per_kg_K", "J/(kg.K)"),
    ("_W_per_m_K", "W/(m.K)"),
    ("_W_m_per_K", "W.m/K"),
    ("_kg_per_m", "kg/m"),
    ("_J_per_K", "J/K"),
    ("_W_per_K", "W/K"),
    ("_K_per_m", "K/m"),
    ("_per_K", "1/K"),
    ("_per_s", "1/s"),
    ("_K", "K"),
    ("_W", "W"),
    ("_m", "m"),
    ("_s", "s"),
)


def unit_of(field_name: str) -> str:
    """Unit of a field from its name suffix, ``"-"`` if dimensionless."""
    for suffix, unit in _SUFFIX_UNITS:
        if field_name.endswith(suffix):
            return unit
    return "-"


def scalar_fields(instance) -> list[tuple[str, float]]:
    """``(name, value)`` of the float fields of a dataclass instance, in order."""
    out = []
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        if isinstance(value, float):
            out.append((f.name, value))
    return out


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """One float field of a core parameter dataclass as an FMU parameter."""

    name: str  #: the field's name (the variable's, without a prefix)
    value: float  #: the instance's value: the start
    unit: str  #: as in the description's trailing brackets (``"K, difference"``, ``"-"``)
    description: str  #: the docstring's first line of the field, without the unit
    range: tuple[float, float] | None  #: the dataclass' ``RANGES`` entry


def scalar_field_specs(instance, differences: Iterable[str] = ()) -> list[FieldSpec]:
    """Every float field of ``instance`` as an FMU Real parameter, in order
    (``turbineshell.fmu.interface`` declares one variable per field from it).

    Fields named in ``differences`` are temperature differences: their unit is
    written ``[K, difference]`` so that importers do not apply the degC offset.

    Each parameter gets the range of the dataclass' ``RANGES`` (checked by the FMU
    glue when set); checks that involve several fields stay in the dataclass'
    ``__post_init__``, run in the slave's ``initialize``.
    """
    differences = set(differences)
    ranges = getattr(instance, "RANGES", {})
    return [FieldSpec(name, value, unit_of(name) + (", difference" if name in differences
                                                   else ""),
                      _doc_line(type(instance), name), ranges.get(name))
            for name, value in scalar_fields(instance)]


def _doc_line(cls, name: str) -> str:
    """First description line of ``name`` in a numpydoc Parameters section."""
    pattern = rf"^\s*(?:\w+,\s*)*{name}(?:,\s*\w+)*\s*:[^\n]*\n\s+([^\n]+)$"
    m = re.search(pattern, cls.__doc__ or "", flags=re.MULTILINE)
    text = m.group(1).strip() if m else name.replace("_", " ")
    return re.sub(r"\s*\[[^\]]*\]", "", text)  # the unit is appended by the caller


def read_scalar_fields(slave, vrs: dict) -> dict:
    """Current values of a slave's float-field parameters, ``{field name: value}``, from
    ``vrs`` = ``{field name: value reference}``."""
    return {name: float(slave.values[vr]) for name, vr in vrs.items()}
