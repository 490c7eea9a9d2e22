"""Units and the project's defaults, each written once.

Everything inside the code is SI (K, m, W, s, J); degrees Celsius, hours, days,
millimetres, kilowatts, kilowatt-hours and percentages are for display, results files
and the command-line grammar only, and go through the conversions here (a run's
reported metrics through :func:`turbineshell.core.results.reported_metrics`).

``defaults`` holds the settings that several modules share, by dotted name, in the way
of python-control's ``control.config.defaults``: a module reads its default from it
instead of restating the number.
"""

from __future__ import annotations

#: 0 degC [K].
ZERO_CELSIUS_K = 273.15
#: One hour [s].
HOUR_S = 3600.0
#: One day [s].
DAY_S = 24 * HOUR_S
#: Millimetres per metre [mm/m].
MM_PER_M = 1000.0
#: Watts per kilowatt [W/kW].
W_PER_KW = 1000.0
#: Joules per kilowatt-hour [J/kWh].
J_PER_KWH = W_PER_KW * HOUR_S


def celsius_to_kelvin(t_degC):
    """A temperature in kelvin (not for temperature differences).

    Parameters
    ----------
    t_degC : float or ndarray
        Temperature [degC].

    Returns
    -------
    float or ndarray
        Temperature [K].
    """
    return t_degC + ZERO_CELSIUS_K


def kelvin_to_celsius(t_K):
    """A temperature in degrees Celsius (not for temperature differences).

    Parameters
    ----------
    t_K : float or ndarray
        Temperature [K].

    Returns
    -------
    float or ndarray
        Temperature [degC].
    """
    return t_K - ZERO_CELSIUS_K


def hours(t_s):
    """A time in hours.

    Parameters
    ----------
    t_s : float or ndarray
        Time [s].

    Returns
    -------
    float or ndarray
        Time [h].
    """
    return t_s / HOUR_S


def from_hours(t_h):
    """A time in seconds.

    Parameters
    ----------
    t_h : float or ndarray
        Time [h].

    Returns
    -------
    float or ndarray
        Time [s].
    """
    return t_h * HOUR_S


def millimetres(x_m):
    """A length in millimetres.

    Parameters
    ----------
    x_m : float or ndarray
        Length [m].

    Returns
    -------
    float or ndarray
        Length [mm].
    """
    return x_m * MM_PER_M


def kilowatts(p_W):
    """A power in kilowatts.

    Parameters
    ----------
    p_W : float or ndarray
        Power [W].

    Returns
    -------
    float or ndarray
        Power [kW].
    """
    return p_W / W_PER_KW


def kilowatt_hours(e_J):
    """An energy in kilowatt-hours.

    Parameters
    ----------
    e_J : float or ndarray
        Energy [J].

    Returns
    -------
    float or ndarray
        Energy [kWh].
    """
    return e_J / J_PER_KWH


def percent_of(value, reference):
    """``value`` as a percentage of ``reference`` (the same unit), ``100 value /
    reference`` in that order of operations (every reported percentage is rounded so).

    Parameters
    ----------
    value : float or ndarray
        The quantity [any unit].
    reference : float or ndarray
        What it is a percentage of [the same unit], e.g. the uncontrolled peak
        deflection [m].

    Returns
    -------
    float or ndarray
        ``value`` [% of ``reference``].
    """
    return 100.0 * value / reference


def per_day(count, duration_s):
    """A count over a duration as a rate per day.

    Parameters
    ----------
    count : float or ndarray
        Events over the duration [-].
    duration_s : float
        The duration [s].

    Returns
    -------
    float or ndarray
        Events per day [1/d].
    """
    return count / (duration_s / DAY_S)


#: Shared defaults, by dotted name [SI units].
defaults: dict[str, float] = {
    # the paper's cooldown after a hot shutdown, shown for >= 298 h: every run, the
    # normaliser and the campaign default to it [s]
    "cooldown.duration_s": 300 * HOUR_S,
    # the communication step and the controller's sample period [s]
    "cooldown.step_s": 60.0,
}

#: The default cooldown [s] (``defaults["cooldown.duration_s"]``).
COOLDOWN_S = defaults["cooldown.duration_s"]

__all__ = ["ZERO_CELSIUS_K", "HOUR_S", "DAY_S", "MM_PER_M", "W_PER_KW", "J_PER_KWH",
           "COOLDOWN_S", "celsius_to_kelvin", "kelvin_to_celsius", "hours", "from_hours",
           "millimetres", "kilowatts", "kilowatt_hours", "percent_of", "per_day", "defaults"]
