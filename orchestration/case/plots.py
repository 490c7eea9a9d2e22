"""Figures in the style of the paper's Figures 2, 5 and 6 (matplotlib, PNG).

Profiles are drawn against normalised length (0 = turbine end, 1 = generator
end) at marker times, with the paper's markers "+", "o", "x", "s" for the
1st..4th time; upper-half temperatures dark, lower-half light grey.
Deflections are normalised by the peak deflection of the nominal uncontrolled
cooldown and shown in percent.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from turbineshell.core.units import kelvin_to_celsius

MARKERS = ("+", "o", "x", "s")
DARK, LIGHT = "0.1", "0.65"


def _record_index(time_s: np.ndarray, hours: float) -> int:
    return int(np.argmin(np.abs(time_s - hours * 3600.0)))


def plot_profiles(
    traj,
    node_xi: np.ndarray,
    station_xi: np.ndarray,
    normaliser_m: float,
    marker_hours,
    path: Path,
    title: str,
    run: int = 0,
) -> Path:
    """Three stacked panels against normalised length plus a mid-span history.

    Parameters
    ----------
    traj : turbineshell.core.closed_loop.Trajectory
    node_xi : ndarray
        Normalised positions of the shell nodes of one half.
    station_xi : ndarray
        Normalised positions of the deflection stations (zones, then mid-span).
    normaliser_m : float
        Peak deflection of the nominal uncontrolled cooldown [m].
    marker_hours : sequence of float
        Times of the profiles [h] (up to four, the paper's markers).
    """
    nn = node_xi.size
    order = np.argsort(station_xi)
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 10.5), constrained_layout=True)
    ax_t, ax_dt, ax_y, ax_hist = axes
    for hours, marker in zip(marker_hours, MARKERS, strict=False):
        i = _record_index(traj.time_s, hours)
        shell = kelvin_to_celsius(traj.shell_K[i, :, run])
        label = f"t = {traj.time_s[i] / 3600:.0f} h"
        ax_t.plot(node_xi, shell[:nn], color=DARK, marker=marker, label=f"upper, {label}")
        ax_t.plot(node_xi, shell[nn:], color=LIGHT, marker=marker, label=f"lower, {label}")
        ax_dt.plot(node_xi, shell[:nn] - shell[nn:], color=DARK, marker=marker, label=label)
        y = 100.0 * traj.deflection_m[i, :, run] / normaliser_m
        # the beam is simply supported: zero deflection at both bearings
        ax_y.plot(np.r_[0.0, station_xi[order], 1.0], np.r_[0.0, y[order], 0.0],
                  color=DARK, marker=marker, markevery=list(range(1, order.size + 1)),
                  label=label)
    ax_t.set_ylabel("shell temperature [°C]")
    ax_t.legend(fontsize=6, ncol=2, loc="lower left")
    ax_dt.set_ylabel("upper − lower [K]")
    ax_dt.axhline(0.0, color="0.8", lw=0.8)
    ax_dt.legend(fontsize=7)
    ax_y.set_ylabel("deflection [% of peak]\n(+ = upward)")
    ax_y.axhline(0.0, color="0.8", lw=0.8)
    ax_y.legend(fontsize=7)
    for ax in (ax_t, ax_dt, ax_y):
        ax.set_xlabel("normalised length (0 = turbine end, 1 = generator end)")
        ax.set_xlim(0.0, 1.0)
        ax.grid(alpha=0.3)
    hours = traj.time_s / 3600.0
    mid = 100.0 * traj.deflection_m[:, -1, run] / normaliser_m
    ax_hist.plot(hours, mid, color=DARK)
    for h, marker in zip(marker_hours, MARKERS, strict=False):
        i = _record_index(traj.time_s, h)
        ax_hist.plot(hours[i], mid[i], color=DARK, marker=marker, ls="none", ms=8)
    ppk = mid.max() - mid.min()
    ax_hist.set_title(f"mid-span: peak-to-peak {ppk:.0f} % of peak", fontsize=9)
    ax_hist.axhline(0.0, color="0.8", lw=0.8)
    ax_hist.set_xlabel("time since shutdown [h]")
    ax_hist.set_ylabel("mid-span deflection [%]")
    ax_hist.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_mid_span_comparison(series: dict, normaliser_m: float, path: Path, title: str) -> Path:
    """Mid-span deflection histories of several runs (the paper's Figure 6).

    ``series`` maps a label to ``(time_s, mid_span_m)``.
    """
    fig, ax = plt.subplots(figsize=(6.4, 3.8), constrained_layout=True)
    styles = ({"color": DARK, "ls": "-"}, {"color": LIGHT, "ls": "-", "lw": 2.0},
              {"color": "tab:blue", "ls": "-"}, {"color": "tab:blue", "ls": "--"},
              {"color": DARK, "ls": ":"})
    if len(series) > len(styles):
        raise ValueError(f"{len(series)} series: at most {len(styles)} can be told apart")
    for (label, (time_s, mid)), style in zip(series.items(), styles[:len(series)], strict=True):
        ax.plot(np.asarray(time_s) / 3600.0, 100.0 * np.asarray(mid) / normaliser_m,
                label=label, **style)
    ax.axhline(0.0, color="0.8", lw=0.8)
    ax.set_xlabel("time since shutdown [h]")
    ax.set_ylabel("mid-span deflection [% of uncontrolled peak]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
