"""The trade study under lost authority (``orchestration.analysis.tradeoff``): its report."""

from __future__ import annotations

import pytest

from orchestration.analysis import tradeoff


def _result(w, mid, station):
    return {"case": "4 failed", "zones": "14,15,16,17", "draw": 1, "paper_pct": 22.0,
            "station_weight": "" if w is None else w, "shipped": w is None,
            "midspan_pct": mid, "station_pct": station, "relay_operations_total": 6000}


def test_the_report_names_the_largest_weight_that_meets_the_paper(tmp_path):
    results = [_result(None, 24.4, 57.9), _result(0.0, 10.0, 310.0),
               _result(0.05, 18.9, 65.6), _result(0.1, 24.0, 56.7)]
    md, csv_path = tradeoff.write(results, tmp_path, "cmd")
    text = md.read_text()
    assert "| 4 failed | 14,15,16,17 | 1 | station loop (shipped) | 24.4 | 57.9 | 6000 |" in text
    assert "| 4 failed | 14,15,16,17 | 1 | 0.1 | 24.0 | 56.7 | 6000 |" in text
    assert ("the station loop 24.4 % (paper 22 %), largest station deflection 57.9 %; "
            "w = 0.05, the largest that meets it, 18.9 % with 65.6 %.") in text
    assert csv_path.read_text().splitlines()[0].startswith("case,zones,draw,paper_pct")


def test_the_report_says_when_no_weight_meets_the_paper(tmp_path):
    md, _ = tradeoff.write([_result(None, 24.4, 57.9), _result(0.1, 24.0, 56.7)],
                           tmp_path, "cmd")
    assert "no weight studied meets the paper's value" in md.read_text()


def test_tradeoff_cli_refuses_an_unusable_out(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(SystemExit) as err:
        tradeoff.main(["--out", str(target)])
    assert err.value.code == 2 and "exists and is not a folder" in capsys.readouterr().err
