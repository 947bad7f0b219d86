"""7.5.1's groove in foam (Fig. 7.24), in lockstep: the hand pushes the 5 mm end mill along the
40 mm straight constraint with the spindle running, and the cut is measured against the plan
(the path grown by the cutter: 45 mm long) from the workpiece the run folder keeps."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from knee_ctl.config.scenario import load
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.run_folder.workpiece import FILE_NAME, read_workpiece

SCENARIO = Path(str(resources.files("knee_ctl").joinpath("scenarios/cut_groove.toml")))
KEYS = ("removed_mm3", "planned_mm3", "coverage", "overcut_max_mm", "overcut_rms_mm", "overcut_p95_mm", "overcut_mm3", "undercut_mm3", "peak_cutting_force_n", "mean_cutting_force_n")


@pytest.fixture(scope="module")
def groove(tmp_path_factory):
    out = tmp_path_factory.mktemp("groove")
    resolved = load(SCENARIO)
    summary = run_sim(resolved, resolved.duration_s, out)
    return out, summary


def test_the_groove_is_cut_along_the_plan_and_not_past_it_by_a_millimetre(groove):
    out, summary = groove
    cut = summary["cut"]
    print(json.dumps(cut, indent=1))
    assert all(k in cut for k in KEYS), cut
    assert cut == json.loads((out / "summary.json").read_text())["cut"]
    assert cut["removed_mm3"] > 0 and 0.0 < cut["coverage"] <= 1.0
    # 7.5: the cut against the computer design, an error under 1 mm.
    assert cut["overcut_max_mm"] < 1.0 and cut["overcut_p95_mm"] <= cut["overcut_max_mm"]
    assert cut["overcut_rms_mm"] <= cut["overcut_max_mm"]
    # The foam resists: the force on the cutter was felt, its peak above its mean.
    assert 0.0 < cut["mean_cutting_force_n"] < cut["peak_cutting_force_n"] < 9.0
    assert summary["safe_state_entries"][-1]["cause"] == "stop" and len(summary["safe_state_entries"]) == 1


def test_the_groove_runs_the_plans_length_beyond_the_path_by_the_cutters_radius(groove):
    """The thesis's 40 mm line cuts 45 mm: the path (130–170 mm in x) grown by 2.5 mm at its
    end; it starts at the block's end face (133 mm). 5 mm wide, 2 mm deep."""
    out, _ = groove
    initial, final, stats = read_workpiece(out / FILE_NAME)
    removed = np.argwhere((initial.materials != 0) & (final.materials == 0))
    p = initial.centres(removed.astype(float)) * 1e3
    h = initial.voxel_m * 1e3
    print("x", p[:, 0].min(), p[:, 0].max(), "y", p[:, 1].min(), p[:, 1].max(), "z", p[:, 2].min(), p[:, 2].max())
    assert p[:, 0].min() == pytest.approx(133.0, abs=h) and p[:, 0].max() == pytest.approx(172.5, abs=2 * h)
    assert p[:, 1].max() - p[:, 1].min() == pytest.approx(5.0, abs=2 * h)
    assert p[:, 2].max() == pytest.approx(2.0, abs=h) and p[:, 2].min() == pytest.approx(0.0, abs=h)
    assert stats["removed_m3"] * 1e9 == pytest.approx(len(removed) * h**3, rel=1e-9)


def test_the_lockstep_records_the_cutting_force_and_removal_rate_every_host_period(groove):
    from knee_ctl.run_folder.workpiece import CUTTING_COLUMNS, CUTTING_TABLE

    out, summary = groove
    with np.load(out / CUTTING_TABLE) as d:
        columns, data = [str(c) for c in d["columns"]], d["data"]
    assert columns == list(CUTTING_COLUMNS) and len(data) == summary["host_cycles"]
    col = {c: data[:, i] for i, c in enumerate(columns)}
    cut = summary["cut"]
    # Samples of the force the rig tallied in every plant step: never above its peak.
    assert 0 < col["cutting_force_n"].max() <= cut["peak_cutting_force_n"] + 1e-3
    assert np.all(np.diff(col["removed_m3"]) >= 0) and col["removed_m3"][-1] * 1e9 == pytest.approx(cut["removed_mm3"], rel=0.01)
    # While the cutter moves through the foam it removes material: the rate is the foam's
    # section (2 mm × 5 mm) times the feed, 10 mm² × 6.5 mm/s.
    moving = (col["time_s"] > 4.0) & (col["time_s"] < 7.0)
    rate_mm3_s = float(np.median(col["removal_rate_m3_per_s"][moving])) * 1e9
    print("removal rate", rate_mm3_s, "mm³/s")
    assert 40.0 < rate_mm3_s < 100.0
