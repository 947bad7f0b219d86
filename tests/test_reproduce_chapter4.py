"""Chapter 4's closed forms against the lockstep simulation of the one-link rig (2 %)."""

import pytest

from knee_ctl.thesis.check_chapter4 import TOLERANCE, checks


@pytest.mark.parametrize("cid, check", checks(), ids=[c for c, _ in checks()])
def test_lockstep_agrees_with_chapter_4(cid, check):
    r = check()
    assert r["pass"], f"{cid}: thesis {r['thesis']:.6g} vs ours {r['ours']:.6g} {r['unit']} (error {r['rel_error']}, tolerance {TOLERANCE})"


def test_reproduce_writes_the_report(tmp_path):
    import json

    from knee_ctl.thesis.reproduce import run

    results = run(tmp_path, chapters=("chapter4",))
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert [r["id"] for r in on_disk] == [r["id"] for r in results]
    assert {"id", "thesis", "ours", "unit", "pass"} <= set(on_disk[0])
    assert "| eq4.33 |" in (tmp_path / "report.md").read_text()
