"""The live view's cut region from the material really removed (Fig. 7.34): the target's
workpiece samples against the grid as the run started, per cell the depth reached below the
workpiece's top; with eq. 6.18's cutting, the cutter's path as before."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from knee_ctl.config.scenario import load
from knee_ctl.live.frames import BLOCK, RemovedRegion, removed_region

H = 0.2e-3


def _grid() -> np.ndarray:
    """A 16 × 16 × 20 block with its top 3 voxels' faces lower at i < 8 (a step)."""
    g = np.ones((16, 16, 20), dtype=np.uint8)
    g[:8, :, 17:] = 0
    return g


def _sample(now: np.ndarray, blocks: list[tuple[int, int, int]]) -> dict:
    vox = np.zeros((len(blocks), BLOCK, BLOCK, BLOCK), dtype=np.uint8)
    for n, b in enumerate(blocks):
        lo = np.array(b) * BLOCK
        part = now[lo[0] : lo[0] + BLOCK, lo[1] : lo[1] + BLOCK, lo[2] : lo[2] + BLOCK]
        vox[n, : part.shape[0], : part.shape[1], : part.shape[2]] = part
    return {"blocks": np.array(blocks), "voxels": vox}


def test_the_depth_reached_is_below_the_top_the_workpiece_had_there():
    g = _grid()
    r = RemovedRegion(g, [0.01, 0.02, -0.004], H)
    assert r.per_cell == round(0.5e-3 / H) and r.cell_m == pytest.approx(r.per_cell * H)
    now = g.copy()
    now[2, 3, 15:17] = 0  # 2 voxels below the low top (17 voxels high)
    now[12, 3, 16:20] = 0  # 4 below the high top (20)
    cells = r.apply(_sample(now, [(0, 0, 1), (1, 0, 2), (1, 0, 1)]))
    got = {(round((x - 0.01) / r.cell_m - 0.5), round((y - 0.02) / r.cell_m - 0.5)): d for x, y, d in cells}
    assert got == {(2 // r.per_cell, 3 // r.per_cell): pytest.approx(2 * H), (12 // r.per_cell, 3 // r.per_cell): pytest.approx(4 * H)}
    # Deeper in one cell: it comes again; the same blocks again: nothing new.
    now[12, 3, 10:16] = 0
    again = r.apply(_sample(now, [(1, 0, 1), (1, 0, 2)]))
    assert len(again) == 1 and again[0][2] == pytest.approx(10 * H)
    assert r.apply(_sample(now, [(1, 0, 1), (1, 0, 2)])) == []


def test_a_block_at_the_grids_end_and_material_never_there_are_not_cut():
    g = np.zeros((10, 9, 12), dtype=np.uint8)
    g[:, :, :6] = 3
    r = RemovedRegion(g, [0, 0, 0], H)
    now = g.copy()
    now[9, 8, 5] = 0
    cells = r.apply(_sample(now, [(1, 1, 0)]))
    assert len(cells) == 1 and cells[0][2] == pytest.approx(H)
    assert r.apply({"blocks": np.zeros((0, 3), dtype=np.int64), "voxels": np.zeros((0, 8, 8, 8), dtype=np.uint8)}) == []


def test_a_material_scenario_shows_the_material_removed_and_eq_618s_the_path():
    scenarios = Path(str(resources.files("knee_ctl").joinpath("scenarios")))
    r = removed_region(load(scenarios / "cut_groove.toml"))
    assert r is not None and r.initial.any() and not np.isnan(r.top_z).all()
    assert removed_region(load(scenarios / "default.toml")) is None


@pytest.mark.slow
def test_a_live_run_shows_the_groove_the_mouse_cut_as_the_workpiece_has_it(tmp_path):
    """Real processes: the groove's run with --live, the mouse's hand (POST /api/hand) drags the
    cutter along the path; /api/cut's cells, each at its last depth, are the material the
    target's workpiece.npz says was removed, cell by cell."""
    import json
    import re
    import subprocess
    import sys
    import threading
    import time
    import urllib.error
    import urllib.request

    from knee_ctl.run_folder.workpiece import read_workpiece

    scenario = tmp_path / "cut_groove.toml"
    source = Path(str(resources.files("knee_ctl").joinpath("scenarios/cut_groove.toml")))
    scenario.write_text(source.read_text() + '\n[realtime]\ntarget_cpu = "none"\n')
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "knee_ctl.cli.main", "run", "--live", "--port", "0", "--scenario", str(scenario), "--duration", "8", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    found: dict = {}
    ready = threading.Event()

    def read():
        assert proc.stderr is not None
        for line in proc.stderr:
            m = re.search(r"http://127\.0\.0\.1:(\d+)/\?token=([\w-]+)", line)
            if m and not ready.is_set():
                found.update(port=int(m.group(1)), token=m.group(2))
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert ready.wait(90), "no live-view URL"
        base = f"http://127.0.0.1:{found['port']}"
        headers = {"X-Knee-Token": found["token"]}

        def get(path):
            return json.loads(urllib.request.urlopen(urllib.request.Request(base + path, headers=headers), timeout=10).read())

        def hand(x):
            body = json.dumps({"x_m": x, "y_m": 0.157, "on_handle": True}).encode()
            req = urllib.request.Request(base + "/api/hand", data=body, headers=headers | {"Content-Type": "application/json", "Origin": base}, method="POST")
            urllib.request.urlopen(req, timeout=10).read()

        assert get("/api/config")["cut_kind"] == "removed"
        t0 = time.monotonic()
        cut: list = []
        while time.monotonic() - t0 < 60:
            s = time.monotonic() - t0
            try:
                hand(0.131 + min(s, 6.0) * 0.004)  # the anchor ahead of the cutter, along +x
            except urllib.error.HTTPError as e:
                if e.code != 409:  # 409: no state from the target yet
                    raise
            except (urllib.error.URLError, ConnectionError):
                break  # the run ended
            try:
                cut = get("/api/cut")["cut"]
            except (urllib.error.URLError, ConnectionError):
                break
            time.sleep(0.05)
        proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        reader.join(10)  # the pipe ends with the process
        assert proc.stderr is not None
        proc.stderr.close()
    assert cut, "nothing cut"
    initial, final, _ = read_workpiece(out / "workpiece.npz")
    region = RemovedRegion(initial.materials, initial.origin_m, initial.voxel_m)
    shown = {}
    for x, y, d in cut:
        shown[(round((x - region.origin_m[0]) / region.cell_m - 0.5), round((y - region.origin_m[1]) / region.cell_m - 0.5))] = d
    # The depth the final grid says each cell reached, computed from it directly.
    gone = (initial.materials != 0) & (final.materials == 0)
    i, j, k = np.nonzero(gone)
    depth = np.zeros_like(region.depth)
    np.maximum.at(depth, (i // region.per_cell, j // region.per_cell), region.top_z[i, j] - (region.origin_m[2] + k * region.h))
    expected = {(int(a), int(b)): float(depth[a, b]) for a, b in np.argwhere(depth > 0)}
    # The last samples may reach the page after its last read: every cell shown is the grid's,
    # and (almost) all the grid's are shown.
    assert set(shown) <= set(expected)
    assert len(shown) >= 0.9 * len(expected)
    assert all(shown[c] <= expected[c] + 1e-9 for c in shown)
    assert max(shown.values()) == pytest.approx(2e-3, abs=initial.voxel_m)  # the groove's 2 mm
