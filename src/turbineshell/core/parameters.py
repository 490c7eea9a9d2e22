"""Parameter sets of the shell thermal and deflection models.

Conventions used everywhere in the project
------------------------------------------
Axial coordinate
    ``x`` runs from the turbine (HP-exhaust) end, ``x = 0``, to the generator
    end, ``x = span_m``; normalised length ``x / span_m`` is in ``[0, 1]``.
Shell nodes
    Each half has ``n_zones_per_half + 2`` finite-difference nodes at
    ``x_j = j * h`` with ``h = span_m / (n_zones_per_half + 1)``: node 0 and the
    last node are unheated half-cells (Neumann ends), nodes 1..n are heated
    elements, one heating zone each.
Zones
    Zones ``1..n`` are the upper half from the turbine end to the generator
    end, zones ``n+1..2n`` the lower half in the same order; with the default
    ``n = 10`` zone 17 sits directly under zone 7.
Deflection
    Positive vertical deflection is upward (hogging), produced by an upper
    half hotter than the lower half; the temperature differential is
    ``dT = T_upper - T_lower``.

All quantities are SI (K, m, W, J, s, kg); temperatures are absolute [K].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .units import celsius_to_kelvin
from .validation import (
    check_bool_vector,
    check_fields,
    check_int_range,
    check_range,
    check_vector,
)

#: Element length of the default preset [m]: a 6 m span split into 11 cell widths.
_H_DEFAULT = 6.0 / 11.0

#: Lower-half loss factors by station, from the reference parameter set: the
#: stations carrying the inlet and outlet nozzles lose more heat.
D11_LOWER_LOSS_PROFILE = (2.1, 1.5, 1.4, 1.5, 2.3, 2.3, 1.5, 1.4, 1.4, 1.4)

# Calibrated values of the default preset ``d11`` (``python -m orchestration.analysis.calibrate``,
# docs/parameters.md): the lower half's thermal mass per metre (5.61 t per element,
# nozzle chests and inlet/outlet sections) and the insulation loss of an upper zone
# fit the uncontrolled cooldown; the heater power is sized so that lower-shell
# losses x6 are held and x7 are not.
D11_LOWER_MASS_KG_PER_M = 10280.2
D11_LOSS_UPPER_W_PER_K = 5.0932
D11_HEATER_POWER_W = 34.0e3


def zone_of(half: str, station: int, n_zones_per_half: int = 10) -> int:
    """Return the 1-based zone number of a heated element.

    Parameters
    ----------
    half : {"upper", "lower"}
    station : int
        1-based heated-element index from the turbine end.
    n_zones_per_half : int
    """
    check_int_range("station", station, 1, n_zones_per_half)
    if half == "upper":
        return station
    if half == "lower":
        return n_zones_per_half + station
    raise ValueError(f"half = {half!r} is invalid: allowed values 'upper', 'lower'")


def station_of(zone: int, n_zones_per_half: int = 10) -> tuple[str, int]:
    """Return ``(half, station)`` for a 1-based zone number (inverse of :func:`zone_of`).

    Parameters
    ----------
    zone : int
        1-based zone, ``1 .. 2 n``.
    n_zones_per_half : int, default 10
    """
    check_int_range("zone", zone, 1, 2 * n_zones_per_half)
    if zone <= n_zones_per_half:
        return "upper", zone
    return "lower", zone - n_zones_per_half


@dataclass(frozen=True)
class ShellParameters:
    """Nominal physical parameters of a two-half shell with heating blankets.

    Distributed shell properties are given per unit length so that the
    finite-difference grid can be refined (``n_zones_per_half``) without
    changing them; blanket properties are per zone, so a refined grid also
    needs a ``lower_loss_profile`` with one entry per station.

    Parameters
    ----------
    n_zones_per_half : int
        Heated elements (= heating zones) per shell half [-].
    span_m : float
        Bearing-to-bearing beam span L [m].
    beam_depth_m : float
        Effective depth t_b of the beam in the thermal-bow formula [m].
        pi*D/4 for a thin ring of mean diameter D = 2 m whose halves differ
        in temperature (moment balance of the ring section).
    thermal_expansion_per_K : float
        Linear expansion coefficient gamma [1/K] (Cr-Mo steel, 316-427 degC).
    specific_heat_J_per_kg_K : float
        Steel specific heat c_p [J/(kg K)].
    mass_per_length_upper_kg_per_m, mass_per_length_lower_kg_per_m : float
        Thermal mass per metre of each half [kg/m].
        3.2 t and 5.61 t per 0.545 m element (d11); the lower half carries
        the nozzle chests and five of the six inlet and outlet sections.
    axial_conduction_W_m_per_K : float
        k*A of each half along the axis [W m/K] (k = 35 W/(m K), A = 0.5 m^2).
    interhalf_conductance_W_per_m_K : float
        Upper-to-lower conductance per metre of span [W/(m K)].
        Conduction around the ring wall from one half to the other, about
        2.4 W/K per element (d11).
    rotor_heat_capacity_J_per_K : float
        Lumped rotor heat capacity [J/K] (d11: 30 t of steel under the 6 m span).
    rotor_conductance_W_per_m_K : float
        Shell-to-rotor convective conductance per metre of each half [W/(m K)].
        About 16 W/K per heated element.
    blanket_contact_conductance_W_per_K : float
        A_s*h_c of one blanket on its shell element [W/K].
    blanket_heat_capacity_J_per_K : float
        Lumped heat capacity of one blanket [J/K].
    blanket_loss_upper_W_per_K : float
        Loss conductance of an upper blanket to ambient [W/K].
        Through the insulation.
    lower_loss_profile : tuple of float
        Lower-half loss conductance by station as a multiple of the upper
        one [-], one entry per station.
    end_loss_W_per_K : float
        Loss conductance of an unheated upper end half-cell to ambient [W/K].
        The lower end cells use the first and last entry of
        ``lower_loss_profile`` as multiplier.
    heater_power_W : float
        Electrical power of one heater when on [W].
    ambient_temperature_K : float
        Ambient temperature outside the insulation [K].
    isolation_contactors : bool
        One isolation contactor in series with each zone's relay, which the
        controller may open (plant input ``isolate_Z``) to de-energise a zone whose
        relay is stuck closed. Per zone, not per group: opening a group's contactor
        on one welded relay would fail the group's healthy heaters with it. False:
        the paper's hardware (the isolation commands have no effect).
    """

    n_zones_per_half: int = 10
    span_m: float = 6.0
    beam_depth_m: float = math.pi * 2.0 / 4.0
    thermal_expansion_per_K: float = 13.5e-6
    specific_heat_J_per_kg_K: float = 550.0
    mass_per_length_upper_kg_per_m: float = 3200.0 / _H_DEFAULT
    mass_per_length_lower_kg_per_m: float = D11_LOWER_MASS_KG_PER_M
    axial_conduction_W_m_per_K: float = 35.0 * 0.5
    interhalf_conductance_W_per_m_K: float = 2.4 / _H_DEFAULT
    rotor_heat_capacity_J_per_K: float = 16.5e6
    rotor_conductance_W_per_m_K: float = 16.0 / _H_DEFAULT
    blanket_contact_conductance_W_per_K: float = 200.0
    blanket_heat_capacity_J_per_K: float = 18.0e3
    blanket_loss_upper_W_per_K: float = D11_LOSS_UPPER_W_PER_K
    lower_loss_profile: tuple[float, ...] = D11_LOWER_LOSS_PROFILE
    end_loss_W_per_K: float = 1.0
    heater_power_W: float = D11_HEATER_POWER_W
    ambient_temperature_K: float = 298.15
    isolation_contactors: bool = True

    #: Allowed closed range of every scalar field (also the FMU parameter ranges).
    RANGES = {
        "span_m": (0.1, 100.0),
        "beam_depth_m": (0.01, 20.0),
        "thermal_expansion_per_K": (0.0, 1e-4),
        "specific_heat_J_per_kg_K": (1.0, 1e4),
        "mass_per_length_upper_kg_per_m": (1.0, 1e7),
        "mass_per_length_lower_kg_per_m": (1.0, 1e7),
        "axial_conduction_W_m_per_K": (0.0, 1e6),
        "interhalf_conductance_W_per_m_K": (0.0, 1e6),
        "rotor_heat_capacity_J_per_K": (1.0, 1e12),
        "rotor_conductance_W_per_m_K": (0.0, 1e6),
        "blanket_contact_conductance_W_per_K": (0.0, 1e6),
        "blanket_heat_capacity_J_per_K": (1.0, 1e10),
        "blanket_loss_upper_W_per_K": (0.0, 1e5),
        "end_loss_W_per_K": (0.0, 1e5),
        "heater_power_W": (0.0, 1e7),
        "ambient_temperature_K": (200.0, 400.0),
    }

    def __post_init__(self):
        n = check_int_range("n_zones_per_half", self.n_zones_per_half, 1, 1000)
        check_fields(self, self.RANGES)
        if self.isolation_contactors not in (0, 1, True, False):
            raise ValueError(f"isolation_contactors = {self.isolation_contactors!r} must be "
                             "a bool")
        object.__setattr__(self, "isolation_contactors", bool(self.isolation_contactors))
        object.__setattr__(
            self,
            "lower_loss_profile",
            check_vector("lower_loss_profile", self.lower_loss_profile, n, 0.0, 1e3),
        )

    @property
    def n_zones(self) -> int:
        """Total number of heating zones (both halves) [-]."""
        return 2 * self.n_zones_per_half

    @property
    def element_length_m(self) -> float:
        """Finite-difference spacing h = L / (n + 1) [m]."""
        return self.span_m / (self.n_zones_per_half + 1)

    @property
    def node_positions_m(self) -> np.ndarray:
        """Axial positions of the shell nodes of one half, ends included [m]."""
        return np.arange(self.n_zones_per_half + 2) * self.element_length_m


def nominal_plant(n_zones_per_half: int = 10) -> ShellParameters:
    """The nominal ``d11`` plant with ``n_zones_per_half`` zones per half: the
    controller's model of the plant (its observer, its blanket heat, its deflection
    map). The lower loss profile, given per station, is resampled along the span for
    another ``n``.

    Parameters
    ----------
    n_zones_per_half : int
        Zones per half ``n`` [-].
    """
    base = ShellParameters()
    if n_zones_per_half == base.n_zones_per_half:
        return base
    old = np.linspace(0.0, 1.0, base.n_zones_per_half)
    profile = np.interp(np.linspace(0.0, 1.0, n_zones_per_half), old, base.lower_loss_profile)
    return replace(base, n_zones_per_half=n_zones_per_half,
                   lower_loss_profile=tuple(float(v) for v in profile))


def _uniform(n: int, value: float) -> tuple[float, ...]:
    return (value,) * n


@dataclass(frozen=True)
class PlantConditions:
    """Faults and component variability applied to one plant.

    Every factor multiplies the nominal value in :class:`ShellParameters`.
    Per-zone tuples follow the zone numbering (upper 1..n, lower n+1..2n).

    Parameters
    ----------
    n_zones : int
        Number of zones (2 * n_zones_per_half) the tuples refer to.
    heater_failed : tuple of bool
        Heater delivers no power whatever its command (open circuit).
    heater_stuck_on : tuple of bool
        Heater delivers full power whatever its command (welded relay);
        wins over ``heater_failed``.
    contact_resistance_factor : tuple of float
        Multiplier of the blanket-to-shell contact resistance [-]: the
        contact conductance is divided by it; 20 models an out-of-spec air gap.
    ambient_loss_factor : tuple of float
        Per-zone multiplier of the blanket loss conductance to ambient [-]
        (component variability).
    loss_lower_factor, loss_upper_factor : float
        Multiplier of all heat losses of the lower / upper half [-]
        (the paper's x6 and x7 cases apply to the lower half).
    rotor_htc_factor, interhalf_htc_factor, axial_conduction_factor : float
        Multipliers of the shell-to-rotor, upper-to-lower and axial
        conductances [-].
    """

    n_zones: int = 20
    heater_failed: tuple[bool, ...] = None
    heater_stuck_on: tuple[bool, ...] = None
    contact_resistance_factor: tuple[float, ...] = None
    ambient_loss_factor: tuple[float, ...] = None
    loss_lower_factor: float = 1.0
    loss_upper_factor: float = 1.0
    rotor_htc_factor: float = 1.0
    interhalf_htc_factor: float = 1.0
    axial_conduction_factor: float = 1.0

    #: Allowed range of every multiplier [-].
    FACTOR_RANGE = (0.0, 1000.0)
    #: Allowed range of the contact resistance factor [-] (it divides).
    CONTACT_RANGE = (1e-3, 1e4)

    def __post_init__(self):
        n = check_int_range("n_zones", self.n_zones, 2, 2000)
        if n % 2:
            raise ValueError(f"n_zones = {n} is odd: it must be 2 * n_zones_per_half")
        defaults = {
            "heater_failed": (False,) * n,
            "heater_stuck_on": (False,) * n,
            "contact_resistance_factor": _uniform(n, 1.0),
            "ambient_loss_factor": _uniform(n, 1.0),
        }
        for name, default in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        for name in ("heater_failed", "heater_stuck_on"):
            object.__setattr__(self, name, check_bool_vector(name, getattr(self, name), n))
        lo, hi = self.CONTACT_RANGE
        object.__setattr__(
            self,
            "contact_resistance_factor",
            check_vector("contact_resistance_factor", self.contact_resistance_factor, n, lo, hi),
        )
        lo, hi = self.FACTOR_RANGE
        object.__setattr__(
            self,
            "ambient_loss_factor",
            check_vector("ambient_loss_factor", self.ambient_loss_factor, n, lo, hi),
        )
        for name in self.scalar_factor_names():
            check_range(name, getattr(self, name), lo, hi)

    @staticmethod
    def scalar_factor_names() -> tuple[str, ...]:
        """Names of the scalar multipliers, in a fixed order."""
        return (
            "loss_lower_factor",
            "loss_upper_factor",
            "rotor_htc_factor",
            "interhalf_htc_factor",
            "axial_conduction_factor",
        )

    def matrix_key(self) -> tuple:
        """Hashable key of everything that changes the system matrix.

        Heater faults only change the input, so runs that differ only in
        failed or stuck heaters share one discretised system.
        """
        return (
            self.contact_resistance_factor,
            self.ambient_loss_factor,
            *(getattr(self, n) for n in self.scalar_factor_names()),
        )

    def with_zone(self, name: str, zone: int, value) -> PlantConditions:
        """Return a copy with per-zone field ``name`` set to ``value`` at 1-based ``zone``.

        Parameters
        ----------
        name : str
            ``heater_failed``, ``heater_stuck_on``, ``contact_resistance_factor`` or
            ``ambient_loss_factor``.
        zone : int
            1-based zone.
        value : bool or float
        """
        if name not in ("heater_failed", "heater_stuck_on", "contact_resistance_factor",
                        "ambient_loss_factor"):
            raise ValueError(f"{name!r} is not a per-zone field of PlantConditions")
        check_int_range("zone", zone, 1, self.n_zones)
        values = list(getattr(self, name))
        values[zone - 1] = value
        return replace(self, **{name: tuple(values)})


@dataclass(frozen=True)
class HotShutdownProfile:
    """Initial temperatures after a hot shutdown.

    The axial profile of both halves rises smoothly (sin^2, zero slope at the
    ends as the Neumann ends require) from the turbine end to the mid-span
    inlets and falls to the generator end. The lower half may start hotter
    near the inlets by a Gaussian bump (``lower_excess_K``; zero in the
    default preset ``d11``, whose halves start equal, so that the deflection
    at shutdown is zero and its U comes from the dynamics).

    Parameters
    ----------
    turbine_end_K : float
        Initial shell temperature at the turbine end x = 0 [K].
    peak_K : float
        Initial shell temperature at the hottest station [K].
    generator_end_K : float
        Initial shell temperature at the generator end x = L [K].
    peak_position : float
        Normalised axial position of the hottest station [-].
    lower_excess_K : float
        Peak excess of the lower half over the upper half [K].
    lower_excess_width : float
        Gaussian 1/e half-width of the lower-half excess, normalised [-].
    rotor_K : float
        Initial rotor temperature [K] (d11: the shell's mean, 430 degC).
    """

    turbine_end_K: float = celsius_to_kelvin(370.0)
    peak_K: float = celsius_to_kelvin(510.0)
    generator_end_K: float = celsius_to_kelvin(330.0)
    peak_position: float = 0.5
    lower_excess_K: float = 0.0
    lower_excess_width: float = 0.2
    rotor_K: float = celsius_to_kelvin(430.0)

    #: Allowed closed range of every field (also the FMU parameter ranges).
    RANGES = {
        "turbine_end_K": (200.0, 1200.0),
        "peak_K": (200.0, 1200.0),
        "generator_end_K": (200.0, 1200.0),
        "peak_position": (0.05, 0.95),
        "lower_excess_K": (-200.0, 200.0),
        "lower_excess_width": (1e-3, 10.0),
        "rotor_K": (200.0, 1200.0),
    }

    def __post_init__(self):
        check_fields(self, self.RANGES)

    def upper(self, xi: np.ndarray) -> np.ndarray:
        """Upper-half temperature at normalised positions ``xi`` [K].

        Parameters
        ----------
        xi : array_like
            ``x / L`` in ``[0, 1]`` [-].
        """
        xi = np.asarray(xi, dtype=float)
        p = self.peak_position
        left = self.turbine_end_K + (self.peak_K - self.turbine_end_K) * np.sin(
            0.5 * np.pi * np.clip(xi / p, 0.0, 1.0)
        ) ** 2
        right = self.generator_end_K + (self.peak_K - self.generator_end_K) * np.sin(
            0.5 * np.pi * np.clip((1.0 - xi) / (1.0 - p), 0.0, 1.0)
        ) ** 2
        return np.where(xi <= p, left, right)

    def lower(self, xi: np.ndarray) -> np.ndarray:
        """Lower-half temperature at normalised positions ``xi`` [K].

        Parameters
        ----------
        xi : array_like
            ``x / L`` in ``[0, 1]`` [-].
        """
        xi = np.asarray(xi, dtype=float)
        bump = np.exp(-(((xi - self.peak_position) / self.lower_excess_width) ** 2))
        return self.upper(xi) + self.lower_excess_K * bump


#: The first preset (until December 2026), kept for comparison: the reference
#: estimates with a lower half 6.4 K hotter at shutdown near the inlets, which
#: gives its U at t = 0 (-33 % of its peak) instead of from the dynamics.
D11_V1 = (
    ShellParameters(
        mass_per_length_lower_kg_per_m=4100.0 / _H_DEFAULT,
        interhalf_conductance_W_per_m_K=5.0 / _H_DEFAULT,
        rotor_heat_capacity_J_per_K=11.0e6,
        blanket_loss_upper_W_per_K=2.0,
        heater_power_W=11.0e3,
    ),
    HotShutdownProfile(lower_excess_K=6.4, rotor_K=celsius_to_kelvin(470.0)),
)

#: Named presets: ``name -> (ShellParameters, HotShutdownProfile)``. ``d11`` is
#: the default (the dataclasses' defaults); docs/parameters.md defends each value.
PRESETS: dict[str, tuple[ShellParameters, HotShutdownProfile]] = {
    "d11": (ShellParameters(), HotShutdownProfile()),
    "d11-v1": D11_V1,
}


def preset(name: str = "d11") -> tuple[ShellParameters, HotShutdownProfile]:
    """Return a named preset, listing the valid names if ``name`` is unknown.

    Parameters
    ----------
    name : str, default "d11"
        A key of :data:`PRESETS`.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(
            f"preset {name!r} is unknown: valid presets are {', '.join(sorted(PRESETS))}"
        ) from None


def field_names(cls) -> tuple[str, ...]:
    """Dataclass field names in declaration order (for FMU parameter export)."""
    return tuple(f.name for f in fields(cls))


__all__ = [
    "D11_LOWER_LOSS_PROFILE",
    "HotShutdownProfile",
    "PRESETS",
    "PlantConditions",
    "ShellParameters",
    "field_names",
    "preset",
    "station_of",
    "zone_of",
]
