"""The bone in the real-time run: the target sends the workpiece's changed 8³ blocks over the
DPM (the ``workpiece`` service) between its ticks at 5 Hz, and the recorder, its own process,
re-meshes them on /scene/bone as the lockstep does. Real processes: 7.5.1's groove through
``knee-ctl run``; the scene's last bone is the surface of the workpiece.npz the target wrote."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from knee_ctl.recording import channels as ch
from knee_ctl.recording.bone import BLOCK, BlockFeed
from knee_ctl.recording.mcap_reader import read_recording
from knee_ctl.recording.picture import _triangles_of, bone_at
from knee_ctl.run_folder.cut_mesh import surface
from knee_ctl.run_folder.workpiece import read_workpiece

SCENARIO = Path(str(resources.files("knee_ctl").joinpath("scenarios/cut_groove.toml")))


@pytest.fixture(scope="module")
def groove(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("groove_rt")
    # The shipped groove, its target on no fixed CPU (a CPU another run holds would refuse it).
    scenario = tmp / "cut_groove.toml"
    scenario.write_text(SCENARIO.read_text() + '\n[realtime]\ntarget_cpu = "none"\n')
    out = tmp / "run"
    proc = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "run", "--scenario", str(scenario), "--out", str(out)], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads((out / "summary.json").read_text()), read_recording(out / "run.mcap")


@pytest.mark.slow
def test_the_recorder_took_every_sample_of_the_workpiece(groove):
    _out, summary, _rec = groove
    r = summary["recorder"]
    assert summary["cut"]["removed_mm3"] > 0
    assert r["workpiece_samples"] >= 1 and r["workpiece_samples_lost"] == 0 and r["workpiece_blocks"] >= r["workpiece_samples"]
    # One update of the scene per whole set of samples, and the first mesh.
    assert 2 <= r["bone_updates"] <= r["workpiece_samples"] + 1


@pytest.mark.slow
def test_the_bone_is_in_the_scene_from_the_start_and_changes_at_5_hz(groove):
    _out, summary, rec = groove
    bone = rec.topics[ch.BONE_TOPIC]
    times_s = (np.array(bone.log_times) - rec.epoch_ns) / 1e9
    assert times_s[0] == 0.0 and len(bone.messages[0].entities) > 10
    # The updates come at the target's 5 Hz (a tick's rounding; none where nothing was cut,
    # and the last, the target's flush after its loop, may come sooner), whenever the recorder
    # took them; each a few tiles, not the whole bone.
    ts2 = summary["ts2_s"]
    gaps = np.diff(times_s[1:-1])
    assert np.all(gaps >= 0.2 - ts2 - 1e-9), gaps
    assert np.allclose(np.round(times_s / ts2) * ts2, times_s, atol=1e-6)
    sizes = [len(m.entities) for m in bone.messages[1:]]
    assert min(sizes) < len(bone.messages[0].entities) / 4


@pytest.mark.slow
def test_the_last_bone_is_the_surface_of_the_workpiece_the_target_left(groove):
    out, _summary, rec = groove
    _, final, _ = read_workpiece(out / "workpiece.npz")
    _, tris, verts = surface(final)
    held, _ = _triangles_of(bone_at(rec, 1e9))
    assert len(held) == len(tris)
    key = lambda p: {tuple(x) for x in np.round(p * 1e7).astype(np.int64).tolist()}  # noqa: E731
    assert key(held.reshape(-1, 3)) == key(verts)


def test_a_feed_writes_each_block_over_the_grid_and_counts_lost_samples():
    rng = np.random.default_rng(3)
    grid = rng.integers(0, 4, size=(19, 9, 12), dtype=np.uint8)
    feed = BlockFeed(grid, np.zeros(3), 0.2e-3)
    now = grid.copy()
    now[8:16, 0:8, 8:12] = 0  # block (1, 0, 1), cut at the grid's end
    vox = np.zeros((1, BLOCK, BLOCK, BLOCK), dtype=np.uint8)
    vox[0, :, :, :4] = now[8:16, 0:8, 8:12]
    sample = {"seq": 1, "time_s": 0.2, "removed_m3": 1e-9, "dims": [19, 9, 12], "more": False, "blocks": np.array([[1, 0, 1]]), "voxels": vox}
    feed.apply(sample)
    assert np.array_equal(feed.materials, now) and feed.due()
    feed.apply(sample | {"seq": 4})
    assert feed.lost == 2
    with pytest.raises(ValueError, match="grid"):
        feed.apply(sample | {"dims": [1, 2, 3]})
