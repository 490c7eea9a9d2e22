"""The figures of the observability page (:mod:`.report`)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .study import HSV_TOLERANCE  # noqa: E402


def authority_figure(auth: dict, path: Path, n: int = 10) -> None:
    """Steady and 10 h mid-span gain of each heater by station, upper vs lower."""
    x = np.arange(1, n + 1)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for ax, key, title in ((axes[0], "dc_m", "steady state, heater held on"),
                           (axes[1], "step_10h_m", "after 10 h on, from rest")):
        v = auth[key] * 1e3
        ax.bar(x - 0.2, v[:n], 0.4, label="upper zone (1-10)", color="tab:red")
        ax.bar(x + 0.2, v[n:], 0.4, label="lower zone (11-20)", color="tab:blue")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("station (zone number in the upper half)")
        ax.set_xticks(x)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("mid-span deflection per heater [mm]")
    axes[0].legend(fontsize=8)
    fig.suptitle("Authority of each heater over the mid-span deflection (34 kW, nominal plant)",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def elimination_figure(study: dict, path: Path) -> None:
    """Worst zone error along the greedy elimination paths, with the bound."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    cov = study["cov"]
    k = [len(s) for s in cov.path]
    ax.semilogy(k, cov.worst, "o-", label=f"covariance sigma (q = {study['q_K']} K, "
                f"r = {study['r_K']} K)")
    if "mis" in study:
        mis = study["mis"]
        ax.semilogy([len(s) for s in mis.path], mis.worst, "s-",
                    label=f"worst |error|, {study['draws']} variability draws, 300 h")
    ax.axhline(study["bound_K"], color="k", ls="--", lw=1, label=f"bound {study['bound_K']} K")
    ax.set_xlabel("thermocouples kept (greedy backward elimination)")
    ax.set_xticks(range(0, 21, 2))
    ax.set_ylabel("worst zone-temperature estimation error [K]")
    ax.invert_xaxis()
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def hankel_figure(hsv: np.ndarray, path: Path) -> None:
    """Hankel singular values of the heaters-to-mid-span system."""
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    h = hsv[hsv > 0]
    ax.semilogy(np.arange(1, h.size + 1), h * 1e3, "o-", ms=3)
    ax.axhline(HSV_TOLERANCE * hsv[0] * 1e3, color="k", ls="--", lw=1,
               label=f"{HSV_TOLERANCE:g} x the largest")
    ax.set_xlabel("index")
    ax.set_ylabel("Hankel singular value [mm]")
    ax.set_title("20 heaters -> mid-span deflection", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def sensor_loss_figure(study: dict, path: Path) -> None:
    """Worst zone error with each single thermocouple lost from the full set."""
    fig, ax = plt.subplots(1, 2 if "mis" in study else 1, figsize=(10, 3.6), squeeze=False)
    items = [("cov", "covariance sigma [K]")] + ([("mis", "worst |error| under variability [K]")]
                                                  if "mis" in study else [])
    for a, (key, label) in zip(ax[0], items, strict=True):
        e = study[key]
        a.bar(np.arange(1, 21), e.first_drop, color=["tab:red"] * 10 + ["tab:blue"] * 10)
        a.axhline(e.worst[0], color="k", lw=1, label="all 20")
        a.set_xticks(np.arange(1, 21))
        a.set_xlabel("thermocouple lost (zone)")
        a.set_ylabel(label)
        a.legend(fontsize=8)
        a.grid(axis="y", alpha=0.3)
    fig.suptitle("Cost of losing one thermocouple (red: upper zones, blue: lower)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
