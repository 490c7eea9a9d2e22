"""Golden reference trajectories (tests/golden/*_ref.csv, see orchestration.case.golden): the
three 300 h cooldowns through the FMUs equal the reviewed files within the stated
tolerances. A failure names the column, the time and both values; if the change was
meant, regenerate with ``python -m orchestration.case.golden`` and review the diff."""

from __future__ import annotations

import numpy as np
import pytest

from orchestration.case import golden
from orchestration.interop.fmus import ensure_built


@pytest.fixture(scope="module")
def fmus():
    return ensure_built()


@pytest.mark.slow
@pytest.mark.parametrize("case", list(golden.CASES))
def test_cooldown_equals_its_golden_file(fmus, case):
    expected = golden.read(golden.GOLDEN_DIR / f"{case}_ref.csv")
    got = golden.run_case(case, fmus)
    assert list(got) == list(expected), "the golden columns changed: regenerate and review"
    for column, want in expected.items():
        have = np.asarray(got[column], dtype=float)
        assert have.shape == want.shape, column
        err = np.abs(have - want)
        worst = int(np.argmax(err))
        assert err[worst] <= golden.tolerance(column), (
            f"{case}: {column} at t = {expected['time_s'][worst] / 3600:g} h is "
            f"{have[worst]!r}, golden {want[worst]!r} (tolerance {golden.tolerance(column)})")


def test_golden_files_round_trip_exactly(tmp_path):
    """17 significant digits: what is written reads back bit for bit, so a regenerated
    file differs from the old one only where the numbers did."""
    expected = golden.read(golden.GOLDEN_DIR / "stuck_on_7_ref.csv")
    path = tmp_path / "x_ref.csv"
    golden.write(path, expected)
    again = golden.read(path)
    for column, values in expected.items():
        np.testing.assert_array_equal(again[column], values)
