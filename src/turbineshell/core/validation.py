"""Argument checks shared by the parameter dataclasses.

Every check raises ``ValueError`` with a message that names the field, the
offending value and the allowed range, so that a user (or an FMU log) can act
on it without reading the source.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def check_range(name: str, value: float, lo: float, hi: float) -> float:
    """Return ``float(value)`` if it is finite and within ``[lo, hi]``.

    Parameters
    ----------
    name : str
        The value's name in the error message.
    value : float
    lo, hi : float
        The closed interval allowed.

    Raises
    ------
    ValueError
        If the value is NaN, infinite or outside the closed interval.
    """
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(
            f"{name} = {value!r} is a boolean, not a number: allowed range [{lo:g}, {hi:g}]"
        )
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} = {value!r} is not a number: allowed range [{lo:g}, {hi:g}]"
        ) from None
    if not math.isfinite(v) or v < lo or v > hi:
        raise ValueError(f"{name} = {value!r} is outside the allowed range [{lo:g}, {hi:g}]")
    return v


def check_int_range(name: str, value: int, lo: int, hi: int) -> int:
    """Return ``int(value)`` if it is an integer within ``[lo, hi]``.

    Parameters
    ----------
    name : str
        The value's name in the error message.
    value : int
    lo, hi : int
        The closed interval allowed.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} = {value!r} is not an integer: allowed range [{lo}, {hi}]")
    if value < lo or value > hi:
        raise ValueError(f"{name} = {value!r} is outside the allowed range [{lo}, {hi}]")
    return int(value)


def check_vector(
    name: str, values: Sequence[float], length: int, lo: float, hi: float
) -> tuple[float, ...]:
    """Return ``values`` as a tuple of floats after checking length and range.

    The message names the first bad element by its 1-based zone/station index,
    matching the zone numbering used in the CLI and FMU variable names.

    Parameters
    ----------
    name : str
        The vector's name in the error message.
    values : sequence of float
    length : int
        The number of entries required.
    lo, hi : float
        The closed interval allowed for every entry.
    """
    seq = tuple(values)
    if len(seq) != length:
        raise ValueError(f"{name} has {len(seq)} entries: exactly {length} are required")
    # fast path (a batch study validates thousands of vectors): every entry a float
    # within finite bounds; NaN and infinities fail the comparison and take the slow
    # path, which names them
    if (math.isfinite(lo) and math.isfinite(hi)
            and all(isinstance(v, float) and lo <= v <= hi for v in seq)):
        return tuple(map(float, seq))
    out = []
    for i, v in enumerate(seq, start=1):
        out.append(check_range(f"{name}[{i}]", v, lo, hi))
    return tuple(out)


def check_bool_vector(name: str, values: Sequence[bool], length: int) -> tuple[bool, ...]:
    """Return ``values`` as a tuple of bools after checking length and type.

    Parameters
    ----------
    name : str
        The vector's name in the error message.
    values : sequence of bool
        Booleans, or the integers 0 and 1.
    length : int
        The number of entries required.
    """
    seq = tuple(values)
    if len(seq) != length:
        raise ValueError(f"{name} has {len(seq)} entries: exactly {length} are required")
    if all(type(v) is bool for v in seq):  # fast path
        return seq
    out = []
    for i, v in enumerate(seq, start=1):
        if isinstance(v, (bool, np.bool_)) or (isinstance(v, (int, np.integer)) and v in (0, 1)):
            out.append(bool(v))
        else:
            raise ValueError(
                f"{name}[{i}] = {v!r} is not a boolean: allowed values true/false or 0/1"
            )
    return tuple(out)


def check_fields(instance, ranges: dict) -> None:
    """Check every field named in ``ranges`` (``{name: (lo, hi)}``) of a dataclass.

    Parameters
    ----------
    instance : dataclass instance
    ranges : dict
        Field name -> ``(lo, hi)``, the closed interval allowed (:func:`check_range`).
    """
    for name, (lo, hi) in ranges.items():
        check_range(name, getattr(instance, name), lo, hi)


def steps_of(value: float, dt_s: float) -> int | None:
    """The number of ``dt_s`` steps in ``value`` if it is a whole number >= 1 (within
    1e-9 of ``value``, or of 1 s for shorter spans), else None: the one rule for run
    durations, sample periods and default experiments.

    Parameters
    ----------
    value : float
        A time span [s].
    dt_s : float
        The step [s].
    """
    if not (dt_s > 0 and math.isfinite(value) and math.isfinite(dt_s)):
        return None
    steps = round(value / dt_s)
    if steps < 1 or abs(steps * dt_s - value) > 1e-9 * max(value, 1.0):
        return None
    return steps


def first_step_at(time_s: float, dt_s: float) -> int:
    """The first communication step at or after ``time_s`` [s]: where the master and the
    in-process loop both start a fault, or act on an operator's reset.

    Parameters
    ----------
    time_s : float
        A time [s].
    dt_s : float
        Communication step [s].
    """
    return int(math.ceil(time_s / dt_s - 1e-9))


def whole_steps(name: str, value: float, dt_s: float) -> int:
    """:func:`steps_of`, or a ValueError naming ``name``, the value and the step.

    Parameters
    ----------
    name : str
        The span's name in the error message.
    value : float
        A time span [s].
    dt_s : float
        The step [s].
    """
    steps = steps_of(value, dt_s)
    if steps is None:
        raise ValueError(
            f"{name} = {value!r} s is not a whole number (>= 1) of communication steps "
            f"of {dt_s!r} s"
        )
    return steps

