"""The one-at-a-time sensitivity study of the uncontrolled cooldown
(orchestration.analysis.sensitivity)."""

from __future__ import annotations

import csv
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

from orchestration.analysis import sensitivity as sens
from orchestration.analysis.calibration import uncontrolled_metrics
from turbineshell.core import PlantConditions, preset
from turbineshell.scenarios import CONTACT_SPREAD, HTC_SPREAD, variability

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def plant():
    return preset("d11")


@pytest.fixture(scope="module")
def rows(plant):
    return sens.sensitivity_table(*plant)


def same(a, b) -> bool:
    """Exact equality of two metrics dataclasses, NaN equal to NaN."""
    return all(
        x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
        for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b), strict=True))


def test_coefficients_are_exactly_the_campaigns_variability():
    """Every factor a variability draw moves, and no other, is a coefficient, with its band."""
    nominal = PlantConditions()
    draw = variability(seed=7, draw=1)
    moved = {f.name for f in dataclasses.fields(draw) if getattr(draw, f.name) !=
             getattr(nominal, f.name)}
    assert moved == {c.field for c in sens.COEFFICIENTS}
    for c in sens.COEFFICIENTS:
        spread = CONTACT_SPREAD if c.field == "contact_resistance_factor" else HTC_SPREAD
        assert (c.low, c.high) == pytest.approx((1 - spread, 1 + spread))
        values = getattr(draw, c.field)
        values = values if isinstance(values, tuple) else (values,)
        assert all(c.low <= v <= c.high for v in values)


def test_conditions_set_one_field_in_every_zone():
    c = next(c for c in sens.COEFFICIENTS if c.field == "contact_resistance_factor")
    cond = c.conditions(0.5)
    assert cond.contact_resistance_factor == (0.5,) * 20
    assert dataclasses.replace(cond, contact_resistance_factor=None) == PlantConditions()


@pytest.mark.parametrize("coefficient", sens.COEFFICIENTS, ids=lambda c: c.field)
def test_factor_one_reproduces_nominal_exactly(plant, coefficient):
    nominal = uncontrolled_metrics(*plant)
    assert same(sens.case_metrics(*plant, coefficient, 1.0), nominal)


def test_table_layout_and_nominal_row(plant, rows):
    nominal = uncontrolled_metrics(*plant)
    assert len(rows) == 1 + 2 * len(sens.COEFFICIENTS)
    first = rows[0]
    assert first.coefficient == sens.NOMINAL
    assert first.peak_mm == 1e3 * nominal.peak_m
    assert first.peak_to_peak_pct == 100 * nominal.peak_to_peak
    assert first.hog_time_h == nominal.hog_time_s / 3600
    for r in rows[1:]:
        assert r.d_peak_mm == pytest.approx(r.peak_mm - first.peak_mm, abs=1e-12)
        assert r.d_hog_time_h == pytest.approx(r.hog_time_h - first.hog_time_h, abs=1e-9)
    # every case moved something: no coefficient is silently ignored
    assert all(r.d_peak_mm != 0.0 for r in rows[1:])


def test_tornado_order_is_by_peak_spread(rows):
    widths = [abs(hi.peak_mm - lo.peak_mm) for lo, hi in sens.tornado_order(rows)]
    assert widths == sorted(widths, reverse=True)
    assert len(widths) == len(sens.COEFFICIENTS)


def peak_of(plant, field, factor):
    return sens.case_metrics(*plant, sens.Coefficient(field, field, 0.5, 1.5), factor).peak_m


def test_stronger_interhalf_coupling_gives_smaller_peak(plant):
    """Physics oracle: the upper-to-lower conductance pulls the halves together."""
    assert peak_of(plant, "interhalf_htc_factor", 1.25) < peak_of(plant, "interhalf_htc_factor",
                                                                  0.75)
    assert peak_of(plant, "interhalf_htc_factor", 4.0) < 0.8 * uncontrolled_metrics(*plant).peak_m


def test_larger_lower_half_losses_give_larger_peak(plant):
    """Physics oracle: a lower half that sheds more heat is cooler, so the hog grows."""
    nominal = uncontrolled_metrics(*plant).peak_m
    assert peak_of(plant, "loss_lower_factor", 1.25) > nominal
    # the same through the campaign's per-zone loss factor, lower zones only
    lower = PlantConditions(ambient_loss_factor=(1.0,) * 10 + (1.25,) * 10)
    assert uncontrolled_metrics(*plant, lower).peak_m > nominal


def test_physics_reading_is_withdrawn_when_a_direction_fails(plant, rows):
    assert "no longer matches" not in sens.physics_reading(rows, plant[0])
    flipped = [dataclasses.replace(r, peak_mm=-r.peak_mm) for r in rows]
    assert "no longer matches" in sens.physics_reading(flipped, plant[0])


@pytest.mark.slow
def test_cli_writes_the_three_files(tmp_path, capsys):
    assert sens.main(["--out", str(tmp_path)]) == 0
    with open(tmp_path / sens.CSV_NAME, newline="") as fh:
        reader = csv.DictReader(fh)
        table = list(reader)
    assert tuple(reader.fieldnames) == sens.COLUMNS
    assert reader.fieldnames[:3] == ["coefficient", "factor", "peak_to_peak_pct"]
    assert len(table) == 1 + 2 * len(sens.COEFFICIENTS)
    assert (tmp_path / sens.FIG_NAME).read_bytes()[:8] == PNG_SIGNATURE
    page = (tmp_path / sens.MD_NAME).read_text()
    assert f"]({sens.FIG_NAME})" in page
    printed = capsys.readouterr().out
    assert printed in page and printed.startswith("| coefficient |")


@pytest.mark.slow
def test_cli_rejects_a_bad_preset_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "orchestration.analysis.sensitivity", "--preset",
                           "nope", "--out", str(tmp_path)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    message = proc.stderr.strip()
    assert len(message.splitlines()) == 1
    assert "'nope'" in message and "d11" in message
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_cli_rejects_an_unusable_output_folder_without_traceback(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = subprocess.run([sys.executable, "-m", "orchestration.analysis.sensitivity", "--out",
                           str(blocker / "docs")], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert f"--out {blocker / 'docs'}" in proc.stderr.strip()
