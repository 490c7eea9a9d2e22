"""The robust controller's named design and its design study's pieces."""

from __future__ import annotations

import numpy as np
import pytest

from orchestration.analysis import design
from turbineshell.core import DeflectionModel, ShellParameters
from turbineshell.core.controller import (
    INTEGRAL_STRUCTURES,
    ROBUST_DESIGN,
    RobustDesign,
    controller_preset,
)


def test_presets_differ_where_the_designs_differ():
    paper, robust = controller_preset("paper"), controller_preset("robust")
    assert not paper.has_integral and not paper.accommodation and paper.hysteresis_K == 2.0
    assert robust.has_integral and robust.accommodation and robust.isolation
    assert robust.hysteresis_K == ROBUST_DESIGN.hysteresis_K
    np.testing.assert_array_equal(paper.gain_matrix, 50e3 * np.eye(10))  # the paper's
    np.testing.assert_array_equal(robust.gain_matrix,
                                  ROBUST_DESIGN.proportional_K_per_mm * 1e3 * np.eye(10))
    with pytest.raises(ValueError, match="controller 'pid' is unknown: valid controllers"):
        controller_preset("pid")
    with pytest.raises(ValueError, match="structure = 'lqr' is unknown"):
        RobustDesign(structure="lqr")


@pytest.mark.parametrize("structure", list(INTEGRAL_STRUCTURES))
def test_every_structure_integrates_the_dominant_mode_at_the_design_rate(structure):
    """Along the dominant output direction u_1 of S, the loop S K_i integrates at
    rate * sigma_1 for the modal designs, rate * sigma_1 / (1 + w^2) for the Tikhonov
    ones (weight w) and rate * u_1' S u_1 for the diagonal one: the candidates
    integrate the mean bending at comparable speeds, as the study assumes."""
    s = DeflectionModel(ShellParameters()).station_sensitivity(10)
    u, sv, vt = np.linalg.svd(s)
    ki = INTEGRAL_STRUCTURES[structure](1.0, s)
    loop = s @ ki  # error -> rate of change of the error's response
    gain = u[:, 0] @ loop @ u[:, 0]
    if structure.startswith("midspan-"):  # weighted: slower than sigma_1, not simpler
        assert 0.0 < gain < sv[0]
        return
    if structure == "diagonal":
        expected = u[:, 0] @ s @ u[:, 0]
    elif structure.startswith("tikhonov-"):
        expected = sv[0] / (1.0 + float(structure.split("-")[1]) ** 2)
    else:
        expected = sv[0]
    assert gain == pytest.approx(expected, rel=1e-6)


def test_midspan_weighting_of_zero_is_the_plain_regularised_inverse():
    """W = I (exponent 0) gives the Tikhonov structure of the same weight."""
    from turbineshell.core.controller.designs import _midspan_weighted, _tikhonov

    s = DeflectionModel(ShellParameters()).station_sensitivity(10)
    np.testing.assert_allclose(_midspan_weighted(0.0)(1.0, s), _tikhonov(0.2)(1.0, s),
                               rtol=1e-12, atol=1e-12)


def test_score_is_the_mean_ratio_to_the_paper():
    result = {"a": {"worst_pct": 22.0, "paper_pct": 22.0},
              "b": {"worst_pct": 68.0, "paper_pct": 34.0}}
    assert design.score(result) == pytest.approx(1.5)
    assert design.worst_ratio(result) == pytest.approx(2.0)


def test_design_cli_rejects_bad_draws(capsys):
    with pytest.raises(SystemExit) as err:
        design.main(["--draws", "0"])
    assert err.value.code == 2 and "--draws 0 is outside 1..100" in capsys.readouterr().err


def test_design_cli_refuses_an_unusable_out_before_the_study(tmp_path, capsys):
    """--out naming a file: exit 2 at once, naming it (the study takes minutes)."""
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(SystemExit) as err:
        design.main(["--out", str(target)])
    assert err.value.code == 2
    assert f"--out {target} exists and is not a folder" in capsys.readouterr().err


def test_candidates_scored_side_by_side_come_back_in_order():
    """``--workers``: the pool returns each job's result in the jobs' order, as one
    process does (spawned processes: the jobs carry everything they need)."""
    jobs = [-3, 1, -2, 5, -8]
    assert design._map(abs, jobs, 2) == design._map(abs, jobs, 1) == [3, 1, 2, 5, 8]


def test_design_cli_rejects_bad_workers(capsys):
    with pytest.raises(SystemExit) as err:
        design.main(["--workers", "0"])
    assert err.value.code == 2 and "--workers 0 is outside 1..256" in capsys.readouterr().err


@pytest.mark.slow
def test_the_exchange_ensemble_compares_nudged_starts_under_both_schemes(monkeypatch):
    """Stage 4's ensemble: its first start is the unmoved nominal cooldown in each
    scheme, the others start from peaks nudged by a microkelvin each, and the verdict
    is the median's and the 90th percentile's ratio against the margin."""
    from turbineshell.core import preset
    from turbineshell.core.closed_loop import simulate, uncontrolled_peak_m

    monkeypatch.setattr(design, "EXCHANGE_ENSEMBLE", 3)
    params, profile = preset()
    peak = uncontrolled_peak_m(params, profile)
    cp = controller_preset("robust", params)
    out = design.exchange_ensemble(cp, params, profile, peak)
    for scheme in ("gauss-seidel", "jacobi"):
        summary, _ = simulate(params, profile, cp, n_runs=1, scheme=scheme)
        pct = 100 * (summary.mid_max_m[0] - summary.mid_min_m[0]) / peak
        assert out[scheme]["pct"][0] == pytest.approx(pct, rel=1e-12)
        assert len(set(out[scheme]["pct"])) == 3  # a microkelvin moves the cycle
        assert out[scheme]["worst_pct"] == max(out[scheme]["pct"])
    assert out["median_ratio"] == pytest.approx(
        out["jacobi"]["median_pct"] / out["gauss-seidel"]["median_pct"])
    assert out["within"] == (max(out["median_ratio"], out["p90_ratio"])
                             <= design.EXCHANGE_MARGIN)
