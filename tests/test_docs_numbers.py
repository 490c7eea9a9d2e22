"""The numbers the README and docs/results.md quote come from the committed result
files (issue 22): the generated blocks equal what the campaign tables give, and the
check fails when a table changes."""

from __future__ import annotations

import subprocess
import sys

from orchestration.case import docs_numbers as dn


def test_the_pages_equal_what_the_result_files_give():
    proc = subprocess.run([sys.executable, "-m", "orchestration.case.docs_numbers",
                           "--check"], cwd=dn.REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == dn.EXIT_OK, proc.stderr


def test_every_block_is_on_a_page_and_a_changed_table_changes_its_block():
    made = {name: make() for name, make in dn.blocks().items()}
    text = "\n".join(page.read_text() for page in dn.PAGES)
    for name in made:
        assert f"<!-- numbers:{name} -->" in text, name
    paper, robust, no_contactors = (dn.read_table(dn.CAMPAIGN / f"table1-{c}.csv")
                                    for c in ("paper", "robust", "robust-no-isolation"))
    robust["2 air gaps"] = robust["2 air gaps"] | {"worst_pct": "13.96"}
    changed = dn.table1_readme(paper, robust, no_contactors)
    assert changed != made["table1-readme"]
    assert "| 2 air gaps | 14 | 30.3 | **14.0** | |" in changed  # at or below: bold
    page = dn.REPO / "README.md"
    assert dn.regenerate(page.read_text(), {"table1-readme": changed}) != page.read_text()


def test_the_sensor_sentence_is_computed_from_the_rows():
    paper, robust = (dn.read_table(dn.CAMPAIGN / "sensors" / f"table1-{c}.csv")
                     for c in ("paper", "robust"))
    nominal = float(robust["nominal"]["worst_pct"])
    single = max(float(robust[r]["worst_pct"]) for k in dn.ABRUPT_SINGLE
                 for r in dn.SENSOR_KINDS[k][0])
    text = dn.sensors_readme(paper, robust)
    assert f"at most {single - nominal:.1f} points" in text
    assert f"({nominal:.1f} %," in text
