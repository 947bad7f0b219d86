"""The mesh constraint's cached table is used only once proven the mesh's (docs/mesh.md, "The
cache"; docs/safety.md, "Derived artefacts"): authenticated by this user's key, checked against
the exact distance at nodes drawn afresh, in a private folder, never through a symbolic link;
and the figures that judge a run come from the mesh itself, whatever the table says."""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from knee_ctl import log as knee_log
from knee_ctl.constraint import GeometryError
from knee_ctl.constraint import mesh as M
from knee_ctl.constraint import spec as constraint_spec
from knee_ctl.constraint import table_cache as TC

ROOT = Path(__file__).resolve().parent.parent
POCKET = ROOT / "knee_ctl" / "scenarios" / "pocket.toml"
MARGIN, BAND = 1.5e-3, 1e-3  # a small ball and a thin band: a rebuild takes about a second
WARNING = re.compile(r"^knee-ctl: warning: mesh table (\S+\.npz): (.+); not used, rebuilt and replaced$")


@pytest.fixture(autouse=True)
def _warnings_on_stderr(monkeypatch: pytest.MonkeyPatch) -> Any:
    """The package's log on stderr, as every process and command sets it (knee_ctl.log), so the
    warning is read where a user reads it; undone after the test."""
    monkeypatch.setenv(knee_log.ENV, str(logging.INFO))
    knee_log.configure("knee-ctl", logging.INFO)
    yield
    knee_log.reset()


@pytest.fixture(scope="module")
def ball(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A ball's mesh and a cache holding its genuine table (each test copies the cache)."""
    import trimesh

    root = tmp_path_factory.mktemp("ball")
    path = root / "ball.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=4.0).export(str(path))
    mesh = M.load_mesh(path, 1e-3)
    digest = M.file_sha256(path)
    table, cached = M.table_for(mesh, digest, MARGIN, BAND, cache=root / "cache")
    assert not cached
    (file,) = (root / "cache").glob("*.npz")
    return {"mesh": mesh, "digest": digest, "table": table, "cache": root / "cache", "name": file.name}


@pytest.fixture
def cache(ball: dict[str, Any], tmp_path: Path) -> Path:
    folder = tmp_path / "cache"
    shutil.copytree(ball["cache"], folder)  # modes kept: the folder and key stay private
    return folder


def _load(ball: dict[str, Any], cache: Path) -> tuple[M.SdfTable, bool]:
    return M.table_for(ball["mesh"], ball["digest"], MARGIN, BAND, cache=cache)


def _warning(err: str, among_other_lines: bool = False) -> tuple[str, str]:
    """The one warning line in `err` (the only line there, unless `among_other_lines`: the CLI's
    own output), as (file, what was found)."""
    lines = [line for line in err.splitlines() if line.strip() and (not among_other_lines or "warning" in line)]
    assert len(lines) == 1, err
    m = WARNING.match(lines[0])
    assert m, lines[0]
    return m[1], m[2]


def old_spot_check_entries(table: M.SdfTable) -> tuple[np.ndarray, np.ndarray]:
    """The 64 (brick, fine-node) entries the former check read, by its fixed seed."""
    rng = np.random.default_rng(0)
    cells = np.argwhere(table.brick_of_cell >= 0)
    pick = cells[rng.integers(0, len(cells), 64)]
    ijk = rng.integers(0, table.brick + 1, (64, 3))
    return table.brick_of_cell[tuple(pick.T)], ijk


def forge_like_the_tester(table: M.SdfTable, shift_m: float = -3e-3) -> M.SdfTable:
    """Every fine node shifted by `shift_m` but the 64 the former fixed-seed check sampled."""
    fine = table.fine + np.float32(shift_m)
    b, ijk = old_spot_check_entries(table)
    fine[b, ijk[:, 0], ijk[:, 1], ijk[:, 2]] = table.fine[b, ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    return M.SdfTable(table.origin, table.step, table.brick, table.coarse, table.brick_of_cell, fine)


def forged_fraction(genuine: M.SdfTable, forged: M.SdfTable) -> float:
    """The fraction of the nodes the look-up reads (each brick's fine nodes, the coarse nodes) that differ."""
    changed = np.count_nonzero(np.abs(forged.fine - genuine.fine) > M.VERIFY_TOLERANCE_M) + np.count_nonzero(np.abs(forged.coarse - genuine.coarse) > M.VERIFY_TOLERANCE_M)
    return changed / (genuine.fine.size + genuine.coarse.size)


def save_with_old_scheme(path: Path, table: M.SdfTable, key: str) -> None:
    """The former cache format: the arrays and a header holding their plain SHA-256."""
    arrays = table.arrays()
    h = hashlib.sha256()
    for k in sorted(arrays):
        h.update(k.encode())
        h.update(str(arrays[k].dtype).encode() + str(arrays[k].shape).encode())
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    meta = {"version": M.TABLE_VERSION, "key": key, "step": table.step, "brick": table.brick, "band": BAND, "digest": h.hexdigest()}
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)  # type: ignore[arg-type]
    path.write_bytes(buf.getvalue())


def _documented_bound() -> tuple[int, float, float]:
    """N, f and the escape probability docs/mesh.md states."""
    text = (ROOT / "docs" / "mesh.md").read_text()
    m = re.search(r"N = ([\d,]+) nodes.*?f = 10⁻³ escapes with probability \(1 − f\)\^N = ([\d.]+)·10⁻(\S+?)[ ,;.]", text, re.S)
    assert m, "docs/mesh.md: the verification's bound is not stated"
    return int(m[1].replace(",", "")), 1e-3, float(m[2]) * 10 ** -int(m[3].translate(str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹", "0123456789")))


# -- the tester's forgery ------------------------------------------------------------------


def test_forgery_with_the_old_digest_is_refused_by_the_hmac(ball: dict[str, Any], cache: Path, capsys: pytest.CaptureFixture[str]) -> None:
    genuine = ball["table"]
    save_with_old_scheme(cache / ball["name"], forge_like_the_tester(genuine), ball["name"][:-4])
    capsys.readouterr()
    table, cached = _load(ball, cache)
    path, why = _warning(capsys.readouterr().err)
    assert path == str(cache / ball["name"]) and why == "it carries no HMAC (not a signed table)"
    assert not cached and np.array_equal(table.fine, genuine.fine)
    assert _load(ball, cache)[1]  # rebuilt and replaced: the next load takes it


def test_forgery_signed_with_the_key_is_refused_by_the_fresh_check(ball: dict[str, Any], cache: Path, capsys: pytest.CaptureFixture[str]) -> None:
    genuine = ball["table"]
    forged = forge_like_the_tester(genuine)
    # The former check passes it: its 64 nodes are the genuine ones.
    b, ijk = old_spot_check_entries(genuine)
    assert np.array_equal(forged.fine[b, ijk[:, 0], ijk[:, 1], ijk[:, 2]], genuine.fine[b, ijk[:, 0], ijk[:, 1], ijk[:, 2]])
    with TC.TableCache(cache) as store:  # a forger of this user's, who can read the key
        M._save(store, ball["name"], forged, ball["name"][:-4], BAND)
    capsys.readouterr()
    table, cached = _load(ball, cache)
    _, why = _warning(capsys.readouterr().err)
    m = re.fullmatch(r"(\d+) of (\d+) nodes drawn afresh differ from the mesh's exact distance, by up to ([\d.]+) mm", why)
    assert m, why
    bad, n, worst = int(m[1]), int(m[2]), float(m[3])
    assert not cached and np.array_equal(table.fine, genuine.fine)
    assert n == M.VERIFY_NODES and worst == pytest.approx(3.0, abs=1e-3)
    # The nodes are drawn uniformly over all that the look-up reads: the share found is the
    # forged share, within five standard deviations.
    f = forged_fraction(genuine, forged)
    assert abs(bad / n - f) < 5 * math.sqrt(f * (1 - f) / n) + 1 / n
    # Its chance of escaping is (1 − f)^N: far below what the docs promise for f ≥ 10⁻³.
    docs_n, docs_f, docs_p = _documented_bound()
    assert docs_n == M.VERIFY_NODES and (1 - docs_f) ** docs_n == pytest.approx(docs_p, rel=0.05)
    assert f > docs_f and (1 - f) ** n < docs_p


def test_a_forged_coarse_grid_is_found_in_its_share(ball: dict[str, Any]) -> None:
    """The coarse nodes are drawn too, in proportion: forged alone, they are found."""
    g = ball["table"]
    forged = M.SdfTable(g.origin, g.step, g.brick, g.coarse + np.float32(3e-3), g.brick_of_cell, g.fine)
    v, f = np.asarray(ball["mesh"].vertices, dtype=float), np.asarray(ball["mesh"].faces, dtype=np.int64)
    share = forged_fraction(g, forged)
    bad, worst = M.verify(forged, v, f, M.VERIFY_NODES)
    assert 0.0 < share < 0.5 and abs(bad / M.VERIFY_NODES - share) < 5 * math.sqrt(share * (1 - share) / M.VERIFY_NODES)
    assert worst == pytest.approx(3e-3, abs=1e-6)
    assert M.verify(g, v, f, M.VERIFY_NODES) == (0, pytest.approx(0.0, abs=M.VERIFY_TOLERANCE_M))


def test_the_nodes_are_drawn_afresh_at_each_load(ball: dict[str, Any], cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    drawn: list[np.ndarray] = []
    real = M._exact

    def recording(v: np.ndarray, f: np.ndarray, pts: np.ndarray, bound: float = math.inf) -> np.ndarray:
        drawn.append(np.array(pts))
        return real(v, f, pts, bound)

    monkeypatch.setattr(M, "_exact", recording)
    assert _load(ball, cache)[1] and _load(ball, cache)[1]
    a, b = drawn
    assert len(a) == len(b) == M.VERIFY_NODES
    common = {tuple(p) for p in np.round(a, 9)} & {tuple(p) for p in np.round(b, 9)}
    assert len(common) < M.VERIFY_NODES // 10  # two draws share few nodes, by chance alone


# -- the files -----------------------------------------------------------------------------


def test_a_symlink_in_the_cache_is_refused(ball: dict[str, Any], cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    outside = tmp_path / "elsewhere.npz"
    shutil.move(cache / ball["name"], outside)  # a genuine, signed table, outside the cache
    before = outside.read_bytes()
    (cache / ball["name"]).symlink_to(outside)
    capsys.readouterr()
    table, cached = _load(ball, cache)
    _, why = _warning(capsys.readouterr().err)
    assert why == f"a symbolic link (to {outside}), not a file of the cache"
    assert not cached and np.array_equal(table.fine, ball["table"].fine)
    # Replaced by a file of its own; the link's target untouched.
    assert not (cache / ball["name"]).is_symlink() and (cache / ball["name"]).is_file()
    assert outside.read_bytes() == before


def _fifo(p: Path) -> None:
    p.unlink()
    os.mkfifo(p)  # opened without O_NONBLOCK, it would hang the load


def _grow(p: Path) -> None:
    with p.open("r+b") as f:
        f.truncate(1 << 36)  # sparse: 64 GiB by its size, nothing on the disk


@pytest.mark.parametrize(
    ("plant", "why"),
    [
        pytest.param(lambda p: os.link(p, p.with_name("other")), "2 hard links to it (a file linked in from elsewhere)", id="hard link"),
        pytest.param(lambda p: p.chmod(0o666), "writable by group or others (mode 0666)", id="writable by others"),
        pytest.param(_fifo, "not a regular file", id="fifo"),
        pytest.param(_grow, "68,719,476,736 bytes, more than a table of this grid can be", id="too large"),
    ],
)
def test_a_cached_file_that_is_not_plainly_ours_is_refused(ball: dict[str, Any], cache: Path, plant: Any, why: str, capsys: pytest.CaptureFixture[str]) -> None:
    plant(cache / ball["name"])
    capsys.readouterr()
    table, cached = _load(ball, cache)
    assert _warning(capsys.readouterr().err)[1].startswith(why)
    assert not cached and np.array_equal(table.fine, ball["table"].fine)
    assert _load(ball, cache)[1]


def test_a_flipped_byte_fails_authentication(ball: dict[str, Any], cache: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = cache / ball["name"]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 1
    path.write_bytes(bytes(data))
    capsys.readouterr()
    assert not _load(ball, cache)[1]
    assert "fails authentication" in _warning(capsys.readouterr().err)[1]


@pytest.mark.parametrize("mode", [0o777, 0o775, 0o757])
def test_a_cache_folder_others_can_write_is_refused(ball: dict[str, Any], cache: Path, mode: int) -> None:
    cache.chmod(mode)
    with pytest.raises(TC.CacheRefused) as e:
        _load(ball, cache)
    assert str(e.value) == f"mesh table cache {cache}: writable by group or others (mode {mode:04o}); run `chmod go-w {cache}` or set KNEE_CTL_CACHE_DIR to a private folder"
    assert isinstance(e.value, GeometryError)


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a folder to another user needs root")
def test_a_cache_folder_of_another_user_is_refused(ball: dict[str, Any], cache: Path) -> None:
    os.chown(cache, 54321, -1)
    with pytest.raises(TC.CacheRefused, match=re.escape(f"mesh table cache {cache}: owned by uid 54321, not by this user")):
        _load(ball, cache)


def test_a_new_cache_and_its_key_are_private(ball: dict[str, Any], tmp_path: Path) -> None:
    folder = tmp_path / "made" / "here"
    old = os.umask(0o022)
    try:
        _load(ball, folder)
    finally:
        os.umask(old)
    assert folder.stat().st_mode & 0o777 == 0o700
    assert (folder / "key").stat().st_mode & 0o777 == 0o700
    key = folder / "key" / "hmac.key"
    assert key.stat().st_mode & 0o777 == 0o600 and key.stat().st_size == 32
    assert [p.name for p in (folder / "key").iterdir()] == ["hmac.key"]  # no temporary left
    assert key.read_bytes() != (ball["cache"] / "key" / "hmac.key").read_bytes()  # 32 random bytes each


@pytest.mark.parametrize(
    ("plant", "named", "words"),
    [
        pytest.param(lambda k: k.chmod(0o644), "key", "readable or writable by others (mode 0644), so it may be known; remove it", id="readable by others"),
        pytest.param(lambda k: k.chmod(0o640), "key", "readable or writable by others (mode 0640)", id="readable by the group"),
        pytest.param(lambda k: (k.rename(k.with_name("real")), k.symlink_to(k.with_name("real"))), "key", "a symbolic link; remove it", id="symlink"),
        pytest.param(lambda k: k.write_bytes(b"short"), "key", "5 bytes, not a key of 32", id="short"),
        pytest.param(lambda k: k.parent.chmod(0o755), "folder", "must be this user's alone (mode 0755", id="folder open"),
    ],
)
def test_a_key_file_others_could_know_is_refused(ball: dict[str, Any], cache: Path, plant: Any, named: str, words: str) -> None:
    key = cache / "key" / "hmac.key"
    plant(key)
    with pytest.raises(TC.CacheRefused) as e:
        _load(ball, cache)
    what = f"mesh table key {key}: " if named == "key" else f"mesh table key folder {key.parent}: "
    assert str(e.value).startswith(what) and words in str(e.value) and "\n" not in str(e.value)


def test_the_scenario_refuses_a_cache_others_can_write(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "shared"
    folder.mkdir()
    folder.chmod(0o777)
    r = subprocess.run(
        [sys.executable, "-m", "knee_ctl.cli.main", "sim", "--scenario", str(POCKET), "--duration", "0.1", "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        env={**os.environ, "KNEE_CTL_CACHE_DIR": str(folder)},
        timeout=600,
    )
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert lines == [f"scenario error: mesh table cache {folder}: writable by group or others (mode 0777); run `chmod go-w {folder}` or set KNEE_CTL_CACHE_DIR to a private folder"]


def test_the_mesh_is_parsed_from_the_bytes_that_were_hashed(tmp_path: Path, ball: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    """A mesh file swapped after the check is refused by its hash, whatever is read next."""
    import trimesh

    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=4.0).export(str(path))
    spec = {"file": str(path), "sha256": M.file_sha256(path), "scale_to_m": 1e-3, "side": "inside", "zone2_width_m": 1e-3, "table_margin_m": 3e-3}
    real = M.read_mesh_file
    swapped: list[int] = []

    def swap_after_reading(p: Path, what: str = "constraint") -> bytes:
        data = real(p, what)
        trimesh.creation.icosphere(subdivisions=3, radius=5.0).export(str(path))  # swapped at once
        swapped.append(1)
        return data

    monkeypatch.setattr(M, "read_mesh_file", swap_after_reading)
    monkeypatch.setenv("KNEE_CTL_CACHE_DIR", str(tmp_path / "cache"))
    c = M.build_mesh_constraint(spec)
    assert swapped and c.mesh.extents[0] == pytest.approx(8e-3, rel=1e-3)  # the ball that was hashed
    monkeypatch.setattr(M, "read_mesh_file", real)
    with pytest.raises(GeometryError, match="changed since the scenario was checked"):
        M.build_mesh_constraint(spec)


# -- the judge ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pocket_cache(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A cache holding the pocket's genuine table, and the table."""
    from knee_ctl.config import scenario

    folder = tmp_path_factory.mktemp("pocket") / "cache"
    resolved = scenario.load(POCKET)
    c = resolved.constraint
    mesh = M.load_mesh(Path(c["file"]), c["scale_to_m"])
    band = max(M.BAND_M, c["zone2_width_m"] + 5e-4)
    table, _ = M.table_for(mesh, c["sha256"], c["table_margin_m"] + band, band, cache=folder)
    (file,) = folder.glob("*.npz")
    return {"cache": folder, "name": file.name, "table": table, "band": band, "resolved": resolved}


def _plant(pocket: dict[str, Any], folder: Path, coarse_too: bool = False) -> M.SdfTable:
    """The tester's forgery of the pocket's table (with `coarse_too`, every coarse node
    shifted as well), signed with the cache's own key."""
    shutil.copytree(pocket["cache"], folder)
    forged = forge_like_the_tester(pocket["table"])
    if coarse_too:
        forged = M.SdfTable(forged.origin, forged.step, forged.brick, forged.coarse - np.float32(3e-3), forged.brick_of_cell, forged.fine)
    with TC.TableCache(folder) as store:
        M._save(store, pocket["name"], forged, pocket["name"][:-4], pocket["band"])
    return forged


def _exact_past_boundary_mm(run: Path, resolved: Any) -> tuple[np.ndarray, np.ndarray]:
    """Every tick's distance past the pocket's boundary (mm), from the run's telemetry and the
    mesh alone, by trimesh (not the code that wrote the summary); and the cutter's points in
    the mesh's frame."""
    import trimesh

    from knee_ctl.config.scenario import build_arm
    from knee_ctl.run_folder.write import load_telemetry
    from knee_ctl.wire.messages import COL

    _, tel = load_telemetry(run)
    xyz = build_arm(resolved).forward_many(tel[:, COL["q0"] : COL["q0"] + 3])
    frame = resolved.constraint["frame"]
    assert frame["rotation_deg"] == [0.0, 0.0, 0.0]
    local = xyz - np.asarray(frame["origin_m"])
    mesh = trimesh.load_mesh(resolved.constraint["file"])
    mesh.apply_scale(resolved.constraint["scale_to_m"])
    # trimesh's sign: > 0 inside; the pocket is cut from the inside ("inside"): past = −inside.
    return -trimesh.proximity.signed_distance(mesh, local) * 1e3, local


@pytest.mark.slow
def test_a_planted_table_is_refused_end_to_end(pocket_cache: dict[str, Any], tmp_path: Path) -> None:
    """knee-ctl sim with the tester's forgery planted, signed with the key: the run refuses it in
    one line, rebuilds, and its max_penetration_mm is the mesh's exact figure; the table's
    figure of the same ticks agrees with it within the table's stated accuracy (0.029 mm)."""
    folder = tmp_path / "cache"
    _plant(pocket_cache, folder)
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "knee_ctl.cli.main", "sim", "--scenario", str(POCKET), "--duration", "1", "--out", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "KNEE_CTL_CACHE_DIR": str(folder)},
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    path, why = _warning(r.stderr, among_other_lines=True)
    print(f"\n{path}: {why}")
    assert path == str(folder / pocket_cache["name"]) and "nodes drawn afresh differ from the mesh's exact distance, by up to 3.000 mm" in why
    summary = json.loads((out / "summary.json").read_text())
    past, local = _exact_past_boundary_mm(out, pocket_cache["resolved"])
    assert summary["max_penetration_mm"] == pytest.approx(max(float(past.max()), 0.0), abs=2e-4)
    assert 0.05 < summary["max_penetration_mm"] < 1.0
    inner = M.MeshConstraint(M.load_mesh(Path(pocket_cache["resolved"].constraint["file"]), 1e-3), pocket_cache["table"], 1e-3, "inside")
    table_mm = inner.table_penetration_many(local) * 1e3
    near = np.abs(past) < 2.0
    assert np.max(np.abs(table_mm - past)[near]) < 0.029
    assert abs(max(float(table_mm.max()), 0.0) - summary["max_penetration_mm"]) < 0.029
    worst = np.max(np.abs(table_mm - past)[near])
    print(f"max_penetration_mm {summary['max_penetration_mm']} (trimesh on the mesh: {past.max():.4f}; the genuine table: {table_mm.max():.4f}; largest tick difference within 2 mm {worst:.4f})")


@pytest.mark.slow
def test_a_table_that_steers_cannot_make_the_summary_lie(pocket_cache: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A forgery that shifts the whole table (coarse nodes too) used as if it had escaped the
    check (no nodes drawn): the cutter goes millimetres past the boundary, as the forged table
    allows, and the summary says so, measured on the mesh, while the table's own figure of the
    same ticks would hide it."""
    from knee_ctl.processes.lockstep import run_sim

    folder = tmp_path / "cache"
    forged = _plant(pocket_cache, folder, coarse_too=True)
    monkeypatch.setenv("KNEE_CTL_CACHE_DIR", str(folder))
    monkeypatch.setattr(M, "VERIFY_NODES", 0)
    monkeypatch.setattr(constraint_spec, "_BUILT", {})
    resolved = pocket_cache["resolved"]
    summary = run_sim(resolved, 1.0, tmp_path / "run")
    past, local = _exact_past_boundary_mm(tmp_path / "run", resolved)
    assert summary["max_penetration_mm"] == pytest.approx(float(past.max()), abs=2e-4)
    assert summary["max_penetration_mm"] > 2.0
    inner = M.MeshConstraint(M.load_mesh(Path(resolved.constraint["file"]), 1e-3), forged, 1e-3, "inside")
    table_mm = float(inner.table_penetration_many(local).max()) * 1e3
    causes = [e["cause"] for e in summary["safe_state_entries"]]
    print(f"\nforged table steering: max_penetration_mm {summary['max_penetration_mm']} (trimesh on the mesh: {past.max():.4f}); the table's own figure {table_mm:.4f}; safe states {causes}")
    assert table_mm < 0.5


# -- the run's configuration ----------------------------------------------------------------


@pytest.mark.parametrize("module", ["knee_ctl.processes.target", "knee_ctl.processes.host", "knee_ctl.processes.handpiece"])
def test_a_scenario_json_changed_after_the_launcher_wrote_it_is_refused(module: str, tmp_path: Path, default_resolved: Any) -> None:
    """Each process the launcher starts reads scenario.json back and refuses bytes other than
    the ones whose SHA-256 the launcher gave it."""
    from knee_ctl.config.load import read_resolved, write_resolved

    config = tmp_path / "scenario.json"
    digest = write_resolved(config, default_resolved)
    assert read_resolved(config, digest) == default_resolved
    text = config.read_text()
    forged = re.sub(r'("force_limit_n": )[\d.]+', r"\g<1>150.0", text, count=1)
    assert forged != text
    config.write_text(forged)
    extra = {"knee_ctl.processes.target": ["--command-writer", "00"], "knee_ctl.processes.host": ["--out", str(tmp_path / "out"), "--duration", "1"]}.get(module, [])
    r = subprocess.run([sys.executable, "-m", module, "--config", str(config), "--config-sha256", digest, "--prefix", "forged", *extra], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    (line,) = r.stdout.splitlines()
    assert json.loads(line) == {"error": f"scenario: {config}: changed since the launcher wrote it (its SHA-256 is not the launcher's); run again, with --out a folder that only you can write"}
