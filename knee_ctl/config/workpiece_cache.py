"""A mesh workpiece's voxels (docs/bone.md, A workpiece from a mesh): made once, kept in the
mesh tables' cache (``knee_ctl/constraint/table_cache.py``: this user's folder, each file an
HMAC-SHA256 under this user's key), and proven again at every load before it is used:

- the file is read only through ``TableCache.read`` (no link followed, this user's, one link,
  bounded in size, its HMAC checked before anything is parsed);
- its header names this key (a digest of the placed mesh's vertices and faces, the voxel, the
  materials and this format's version), origin and dims; its voxels inflate to exactly the
  grid's size and hold only the codes this workpiece can have;
- ``VERIFY_VOXELS`` voxels drawn afresh (a generator seeded by ``secrets``) agree with the
  mesh's exact signed distance at their centres: inside or out, and cortical or cancellous,
  wherever the centre is clear of the surface and of the shell's depth. A forged set of a
  fraction f of the voxels escapes with probability (1 − f)^N.

A file that fails is not used: the grid is made again and the file replaced, with a warning
naming it and what was found. The rig is handed the bytes in a file of their own
(``workpiece-<key>.raw`` in the same folder), written whole at every resolution from the
verified (or just made) grid, never read back here.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import secrets
import tempfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.config.mesh_workpiece import CANCELLOUS, CORTICAL, VoxelGrid, voxelise
from knee_ctl.constraint.mesh import _exact, cache_dir
from knee_ctl.constraint.polar_table import GeometryError
from knee_ctl.constraint.table_cache import TableCache, Untrusted, warn

VERSION = 1
#: Voxels checked against the mesh's exact signed distance at every load (the tables' count).
VERIFY_VOXELS = 8192
HEADER_MAX = 4096


@dataclass(frozen=True)
class MeshWorkpiece:
    """A closed mesh placed in the base frame (m) and what its voxels are to hold: a cortical
    shell `cortical_m` deep over cancellous bone, or (None) all of material `code`."""

    mesh: Any
    voxel_m: float
    cortical_m: float | None
    code: int
    origin_m: np.ndarray
    dims: tuple[int, int, int]

    @property
    def key(self) -> str:
        h = hashlib.sha256(json.dumps({"version": VERSION, "voxel": self.voxel_m, "cortical": self.cortical_m, "code": self.code}, sort_keys=True).encode())
        h.update(np.ascontiguousarray(self.mesh.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(self.mesh.faces, dtype=np.int64).tobytes())
        return h.hexdigest()

    @property
    def codes(self) -> set[int]:
        return {0, CORTICAL, CANCELLOUS} if self.cortical_m is not None else {0, self.code}

    def header(self) -> dict[str, Any]:
        return {"version": VERSION, "key": self.key, "origin": [float(x) for x in self.origin_m], "dims": list(self.dims), "voxel": self.voxel_m}


def payload(w: MeshWorkpiece, grid: VoxelGrid) -> bytes:
    """The cached bytes: a line of JSON (the header), then the voxels deflated."""
    return json.dumps(w.header(), sort_keys=True).encode() + b"\n" + zlib.compress(grid.to_bytes(), 6)


def max_bytes(dims: tuple[int, int, int]) -> int:
    """The most a cached grid of these dims can take: zlib's bound on its voxels, and the header."""
    n = math.prod(dims)
    return HEADER_MAX + n + n // 1000 + 64


def parse(data: bytes | memoryview, w: MeshWorkpiece) -> np.ndarray:
    """The voxels of an authenticated file, once its header names this workpiece and its body
    inflates to exactly the grid's voxels, of the codes it can hold; raises Untrusted."""
    raw = bytes(data)
    cut = raw.find(b"\n", 0, HEADER_MAX)
    if cut < 0:
        raise Untrusted("it has no header line")
    try:
        head = json.loads(raw[:cut].decode())
    except ValueError:
        raise Untrusted("its header is not JSON") from None
    if head != json.loads(json.dumps(w.header())):
        raise Untrusted("its header names another mesh, pose, voxel, material or format")
    n = math.prod(w.dims)
    inflate = zlib.decompressobj()
    try:
        body = inflate.decompress(raw[cut + 1 :], n + 1)
    except zlib.error as e:
        raise Untrusted(f"its voxels cannot be inflated ({e})") from None
    if len(body) != n or not inflate.eof or inflate.unconsumed_tail or inflate.unused_data:
        raise Untrusted(f"its voxels are not the grid's {n:,}")
    materials = np.frombuffer(body, dtype=np.uint8).reshape(w.dims)
    found = set(np.unique(materials).tolist())
    if not found <= w.codes:
        raise Untrusted(f"it holds material codes {sorted(found - w.codes)} this workpiece cannot have")
    return materials


def verify(materials: np.ndarray, w: MeshWorkpiece, count: int = VERIFY_VOXELS, rng: np.random.Generator | None = None) -> tuple[int, int]:
    """`count` voxels drawn afresh against the mesh's exact signed distance at their centres:
    how many disagree, of how many were clear enough to judge. Inside or out is judged where
    the centre is a thousandth of a voxel off the surface (the voxeliser's crossings are exact);
    the shell where the exact depth is a voxel's diagonal from the shell's (the voxels' depth is
    taken to the nearest empty voxel's centre)."""
    g = rng if rng is not None else np.random.default_rng(secrets.randbits(128))
    h = w.voxel_m
    idx = np.column_stack([g.integers(0, n, count) for n in w.dims])
    sd = _exact(np.asarray(w.mesh.vertices, dtype=float), np.asarray(w.mesh.faces, dtype=np.int64), w.origin_m + (idx + 0.5) * h)  # < 0 inside
    got = materials[tuple(idx.T)]
    clear = np.abs(sd) > 1e-3 * h
    bad = clear & ((got != 0) != (sd < 0))
    judged = clear
    if w.cortical_m is not None:
        depth, slack = -sd, h * math.sqrt(3.0)
        shell, core = (depth > 1e-3 * h) & (depth < w.cortical_m - slack), depth > w.cortical_m + slack
        bad |= (shell & (got != CORTICAL)) | (core & (got != CANCELLOUS))
    else:
        bad |= (sd < -1e-3 * h) & (got != w.code)
    return int(np.count_nonzero(bad)), int(np.count_nonzero(judged))


def materialise(w: MeshWorkpiece, cache: Path | None = None) -> tuple[VoxelGrid, Path, bool]:
    """The workpiece's grid, from the cache when a file there is authenticated and agrees with
    the mesh, else made (and cached); and the file of its bytes the rig reads. Returns both and
    whether the grid came from the cache."""
    folder = cache if cache is not None else cache_dir()
    key = w.key
    name, rig_name = f"workpiece-{key}.bin", f"workpiece-{key}.raw"
    try:
        store = TableCache(folder)  # a folder or key not to trust raises CacheRefused: the run is refused
    except OSError as e:  # no cache: this run's grid goes to a private folder of its own
        warn(f"mesh workpiece cache {folder}: cannot be used ({e.strerror or e}); the grid is made for this run and not kept")
        made = _make(w)
        path = Path(tempfile.mkdtemp(prefix="knee-ctl-workpiece-")) / rig_name
        path.write_bytes(made.to_bytes())
        return made, path, False
    with store:
        grid: VoxelGrid | None = None
        hit = False
        try:
            data = store.read(name, max_bytes(w.dims))
            if data is not None:
                materials = parse(data, w)
                bad, judged = verify(materials, w)
                if bad:
                    raise Untrusted(f"{bad} of {judged} voxels drawn afresh disagree with the mesh's exact signed distance")
                grid, hit = VoxelGrid(materials, w.origin_m, w.voxel_m), True
        except Untrusted as e:
            warn(f"mesh workpiece {folder / name}: {e}; not used, made again and replaced")
        if grid is None:
            grid = _make(w)
            with contextlib.suppress(OSError):  # an unwritable cache costs the next run the voxelising, nothing else
                store.write(name, payload(w, grid))
        try:
            store.write(rig_name, grid.to_bytes(), signed=False)
        except OSError as e:
            raise GeometryError(f"cutting.workpiece: the grid's file {folder / rig_name} cannot be written ({e.strerror or e}); free space there or set KNEE_CTL_CACHE_DIR to another folder") from None
    return grid, folder / rig_name, hit


def _make(w: MeshWorkpiece) -> VoxelGrid:
    grid = voxelise(w.mesh, w.voxel_m, w.cortical_m, w.code)
    if grid.materials.shape != w.dims or not np.allclose(grid.origin_m, w.origin_m):
        raise AssertionError(f"the voxeliser's grid {grid.materials.shape} is not the one planned {w.dims}")
    return grid
