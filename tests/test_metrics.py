"""One name and one conversion per reported metric (issue 22): the table of
:data:`turbineshell.core.results.REPORTED_METRICS`, what it reports, and the files that
name metrics (the campaign's store, its report, Table 1) naming them by it."""

from __future__ import annotations

import numpy as np
import pytest

from orchestration.campaign.report import TABLE_COLUMNS
from orchestration.campaign.store import METRIC_COLUMNS, RENAMED_COLUMNS
from orchestration.case import table1
from turbineshell.core.results import (
    REPORTED_METRICS,
    LoopSummary,
    loop_metrics,
    reported_metrics,
)

NAMES = [m.name for m in REPORTED_METRICS]
#: A reported unit and the suffix of the names in it.
SUFFIXES = {"%": "_pct", "mm": "_mm", "h": "_h", "kWh": "_kWh", "kW": "_kW",
            "degC": "_degC", "1/d": "_per_day_max"}
#: The metrics summary.json has that are not loop metrics (of the uncontrolled run or
#: of the recording).
NOT_LOOP = ("normaliser_uncontrolled_peak_mm", "uncontrolled_peak_to_peak_pct",
            "reduction_vs_uncontrolled_pct", "final_mean_shell_temperature_degC")


def _summary() -> LoopSummary:
    """Two runs, zones on the first axis."""
    return LoopSummary(
        mid_max_m=np.array([2e-5, 3e-5]), mid_min_m=np.array([-1e-5, 0.0]),
        abs_max_m=np.array([4e-5, 5e-5]),
        relay_operations=np.array([[3, 0], [5, 1], [0, 2]]),
        blanket_max_K=np.array([873.15, 900.0]), heater_energy_J=np.array([7.2e9, 0.0]),
        hold_time_s=np.array([5400.0, np.nan]))


def test_every_metric_has_one_name_ending_in_its_unit():
    assert len(NAMES) == len(set(NAMES))
    for m in REPORTED_METRICS:
        if m.unit == "-":
            assert not m.name.endswith(tuple(SUFFIXES.values())), m
        else:
            assert m.name.endswith(SUFFIXES[m.unit]), m


def test_reported_metrics_convert_to_the_reported_units():
    s = _summary()
    peak, duration = 1e-4, 2 * 86400.0
    r = reported_metrics(s, 0, peak, duration)
    assert r == reported_metrics(loop_metrics(s), 0, peak, duration)
    assert r["peak_to_peak_pct"] == 100.0 * (2e-5 - -1e-5) / peak
    assert r["mid_span_max_pct"] == 100.0 * 2e-5 / peak
    assert r["mid_span_min_pct"] == 100.0 * -1e-5 / peak
    assert r["max_abs_deflection_mm"] == 4e-5 * 1000.0
    assert r["time_to_hold_h"] == 1.5
    assert (r["relay_operations_total"], r["relay_operations_max_zone"]) == (8, 5)
    assert r["relay_operations_by_zone"] == [3, 5, 0]
    assert r["relay_operations_per_zone_per_day_max"] == 2.5
    assert r["heater_energy_kWh"] == 2000.0
    assert r["mean_heater_power_kW"] == pytest.approx(7.2e9 / duration / 1e3, rel=1e-15)
    assert r["max_blanket_temperature_degC"] == pytest.approx(600.0, abs=1e-12)
    assert all(type(r[n]) is int for n in ("relay_operations_total",
                                           "relay_operations_max_zone"))
    assert all(type(r[n]) is float for n in NAMES if n in r and "relay" not in n
               and r[n] is not None)
    later = reported_metrics(s, 1, peak, duration)
    assert later["time_to_hold_h"] is None  # never reached
    assert later["relay_operations_by_zone"] == [0, 1, 2]
    # a metric whose source is absent is not reported (no detection counts here)
    assert "first_detection_h" not in r and list(r) == [n for n in NAMES if n in r]


def test_the_campaign_detection_counts_and_times():
    metrics = {"flagged_zones": np.array([1, 0]), "false_alarms": np.array([0, 0]),
               "first_detection_s": np.array([7200.0, np.nan])}
    assert reported_metrics(metrics, 0, 1.0, 1.0) == {
        "flagged_zones": 1, "false_alarms": 0, "first_detection_h": 2.0}
    assert reported_metrics(metrics, 1, 1.0, 1.0)["first_detection_h"] is None


def test_the_store_table1_and_report_name_metrics_by_their_one_name():
    assert set(METRIC_COLUMNS) <= set(NAMES)
    assert set(RENAMED_COLUMNS.values()) <= set(METRIC_COLUMNS)
    assert not set(RENAMED_COLUMNS) & set(NAMES)  # the old names are gone
    assert set(table1.COLUMNS[4:]) <= set(NAMES) | set(NOT_LOOP)
    old = set(RENAMED_COLUMNS) | {"relay_ops", "median_relay_ops", "max_relay_ops_zone",
                                  "max_relay_ops_zone_per_day", "max_blanket_degC",
                                  "median_detection_h"}
    assert not old & set(TABLE_COLUMNS)
    for column in TABLE_COLUMNS[4:]:  # statistics over a row, after a metric's name
        if column in ("worst_pct", "p99_pct", "p95_pct", "median_pct"):
            continue  # of peak_to_peak_pct
        if column in ("worst_faults", "worst_draw"):
            continue
        metric = column.removeprefix("median_")
        assert metric in NAMES, column


def test_percentages_are_rounded_as_100_x_over_the_normaliser():
    """The one rounding of every percentage (summary.json's), not x * (100 / n)."""
    s = _summary()
    values = np.linspace(1e-6, 3e-4, 2001)
    peak = 2.493848172955634e-4
    for v in values:
        s.mid_max_m[0] = v
        assert reported_metrics(s, 0, peak, 1.0)["mid_span_max_pct"] == 100.0 * v / peak
