"""Tests of parameter validation, zone numbering and immutability."""

from __future__ import annotations

import math
import re
from dataclasses import FrozenInstanceError, replace

import pytest

from turbineshell.core import (
    BeamGeometry,
    HotShutdownProfile,
    PlantConditions,
    ShellParameters,
    StateLayout,
    preset,
    station_of,
    zone_of,
)


def raises_naming(*parts: str):
    """pytest.raises(ValueError) whose message contains every part (literally)."""
    return pytest.raises(ValueError, match="(?s)" + "".join(
        f"(?=.*{re.escape(p)})" for p in parts))


# ----- invalid values --------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "parts"),
    [
        ({"span_m": -1}, ("span_m", "-1", "[0.1, 100]")),
        ({"heater_power_W": math.nan}, ("heater_power_W", "nan", "[0, 1e+07]")),
        ({"heater_power_W": math.inf}, ("heater_power_W", "inf", "[0, 1e+07]")),
        ({"ambient_temperature_K": 25.0}, ("ambient_temperature_K", "25.0", "[200, 400]")),
        ({"specific_heat_J_per_kg_K": "steel"}, ("specific_heat_J_per_kg_K", "'steel'",
                                                 "not a number")),
        ({"n_zones_per_half": 0}, ("n_zones_per_half", "0", "[1, 1000]")),
        ({"n_zones_per_half": 2.5}, ("n_zones_per_half", "2.5", "not an integer")),
        ({"lower_loss_profile": (1.0, 2.0, 3.0)}, ("lower_loss_profile", "3 entries",
                                                   "exactly 10")),
        ({"lower_loss_profile": (1.0,) * 9 + (-2.0,)}, ("lower_loss_profile[10]", "-2.0",
                                                        "[0, 1000]")),
    ],
)
def test_shell_parameters_reject_invalid_values(kwargs, parts):
    """Oracle: the documented ranges; the message names field, value and allowed range."""
    with raises_naming(*parts):
        ShellParameters(**kwargs)


def test_shell_parameters_accept_range_limits():
    """Oracle: the allowed ranges are closed intervals."""
    ShellParameters(span_m=0.1, heater_power_W=0.0, ambient_temperature_K=400.0)
    ShellParameters(n_zones_per_half=3, lower_loss_profile=(1.0, 2.0, 3.0))


NOM = PlantConditions()


@pytest.mark.parametrize(
    ("build", "parts"),
    [
        (lambda: NOM.with_zone("contact_resistance_factor", 3, 0.0),
         ("contact_resistance_factor[3]", "0.0", "[0.001, 10000]")),
        (lambda: NOM.with_zone("heater_failed", 4, "yes"),
         ("heater_failed[4]", "'yes'", "not a boolean", "0/1")),
        (lambda: NOM.with_zone("heater_stuck_on", 2, 0.5), ("heater_stuck_on[2]", "0.5",
                                                            "not a boolean")),
        (lambda: NOM.with_zone("heater_failed", 21, True), ("zone", "21", "[1, 20]")),
        (lambda: NOM.with_zone("heater_failed", 0, True), ("zone", "0", "[1, 20]")),
        (lambda: NOM.with_zone("loss_lower_factor", 1, 2.0), ("loss_lower_factor",
                                                              "per-zone")),
        (lambda: replace(NOM, loss_lower_factor=-1.0), ("loss_lower_factor", "-1.0",
                                                        "[0, 1000]")),
        (lambda: replace(NOM, rotor_htc_factor=math.nan), ("rotor_htc_factor", "nan",
                                                           "[0, 1000]")),
        (lambda: PlantConditions(heater_failed=(False,) * 19), ("heater_failed", "19 entries",
                                                               "exactly 20")),
        (lambda: PlantConditions(n_zones=7), ("n_zones", "7", "odd")),
        (lambda: PlantConditions(n_zones=0), ("n_zones", "0", "[2, 2000]")),
    ],
)
def test_plant_conditions_reject_invalid_values(build, parts):
    """Oracle: the documented ranges; the message names field, value and allowed range."""
    with raises_naming(*parts):
        build()


def test_unknown_preset_lists_valid_names():
    """Oracle: preset() error names the bad key and every valid one."""
    with raises_naming("'nope'", "d11"):
        preset("nope")
    p, prof = preset("d11")
    assert isinstance(p, ShellParameters) and isinstance(prof, HotShutdownProfile)


def test_zone_and_station_reject_out_of_range():
    """Oracle: zones are 1..2n and stations 1..n; the message says so."""
    with raises_naming("zone", "21", "[1, 20]"):
        station_of(21)
    with raises_naming("station", "11", "[1, 10]"):
        zone_of("upper", 11)
    with raises_naming("half", "'middle'", "'upper'", "'lower'"):
        zone_of("middle", 3)


def test_with_zone_sets_one_zone_only():
    """Oracle: with_zone(name, z, v) changes exactly entry z-1, returns a new object."""
    cond = NOM.with_zone("contact_resistance_factor", 17, 20.0)
    assert cond.contact_resistance_factor[16] == 20.0
    assert cond.contact_resistance_factor[:16] == (1.0,) * 16
    assert cond.contact_resistance_factor[17:] == (1.0,) * 3
    assert NOM.contact_resistance_factor == (1.0,) * 20
    assert cond.matrix_key() != NOM.matrix_key()
    # heater faults only change the input, not the system matrix
    assert NOM.with_zone("heater_failed", 3, True).matrix_key() == NOM.matrix_key()


# ----- zone numbering --------------------------------------------------------
@pytest.mark.parametrize("n", [1, 4, 10])
def test_zone_station_round_trip(n):
    """Oracle: station_of is the inverse of zone_of over all zones, both directions."""
    seen = set()
    for half in ("upper", "lower"):
        for station in range(1, n + 1):
            z = zone_of(half, station, n)
            assert station_of(z, n) == (half, station)
            seen.add(z)
    assert seen == set(range(1, 2 * n + 1))
    for z in range(1, 2 * n + 1):
        assert zone_of(*station_of(z, n), n) == z


def test_zone_17_sits_under_zone_7():
    """Oracle: parameters.py convention, lower zone n + j is under upper zone j."""
    assert zone_of("lower", 7) == 17
    assert station_of(17) == ("lower", 7)
    assert station_of(7) == ("upper", 7)
    lay = StateLayout(10)
    # the shell nodes under zones 7 and 17 are at the same axial station
    assert lay.zone_nodes[16] - lay.lower.start == lay.zone_nodes[6] - lay.upper.start == 7


# ----- immutability ----------------------------------------------------------
@pytest.mark.parametrize(
    ("obj", "field"),
    [
        (ShellParameters(), "span_m"),
        (PlantConditions(), "loss_lower_factor"),
        (PlantConditions(), "heater_failed"),
        (HotShutdownProfile(), "peak_K"),
        (BeamGeometry(), "n_elements"),
        (StateLayout(10), "n_zones_per_half"),
    ],
)
def test_dataclasses_are_frozen(obj, field):
    """Oracle: frozen dataclasses refuse attribute assignment."""
    with pytest.raises(FrozenInstanceError):
        setattr(obj, field, getattr(obj, field))


def test_per_zone_fields_are_tuples():
    """Oracle: per-zone fields are normalised to immutable tuples (lists would be mutable)."""
    cond = PlantConditions(heater_failed=[0, 1] * 10, contact_resistance_factor=[2] * 20)
    assert cond.heater_failed == (False, True) * 10
    assert all(type(v) is bool for v in cond.heater_failed)
    assert cond.contact_resistance_factor == (2.0,) * 20
    assert isinstance(ShellParameters(lower_loss_profile=[1] * 10).lower_loss_profile, tuple)


@pytest.mark.parametrize("bad, fragment", [
    (float("nan"), r"contact_resistance_factor\[3\] = nan is outside"),
    (float("inf"), r"contact_resistance_factor\[3\] = inf is outside"),
    (True, r"contact_resistance_factor\[3\] = True is a boolean"),
    (2e4, r"contact_resistance_factor\[3\] = 20000.0 is outside the allowed range"),
])
def test_vector_check_names_the_bad_entry_whatever_its_kind(bad, fragment):
    """The fast path of check_vector hands every bad entry to the slow one, which names it."""
    values = [1.0] * 20
    values[2] = bad
    with pytest.raises(ValueError, match=fragment):
        PlantConditions(contact_resistance_factor=tuple(values))
