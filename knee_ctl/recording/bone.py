"""The workpiece in the scene: its surface as triangle meshes (``foxglove.TriangleListPrimitive``),
re-meshed only where the cutter changed it, and at the end coloured by the cut's distance past
the plan.

The grid is cut into blocks of ``BLOCK``³ marching-cubes cells (the rig's change blocks are 8³
voxels too); a cell joins 2³ voxel centres, so a voxel touches the cells on either side of it
and a change re-meshes the blocks those cells lie in, nothing else. Blocks are gathered into
tiles of ``TILE``³ blocks, one scene entity each (``bone/i,j,k``): an update sends the tiles
whose blocks changed, and the whole bone now and then so that a viewer that seeks has it. The
grid is padded by an empty voxel on every side, so the surface closes where the grid ends.
"""

from __future__ import annotations

import numpy as np
from foxglove.messages import Color, Duration, SceneEntity, SceneEntityDeletion, SceneEntityDeletionType

from knee_ctl.recording import scene_bytes
from knee_ctl.recording.channels import BASE_FRAME
from knee_ctl.recording.scene import timestamp

#: Marching-cubes cells per block edge.
BLOCK = 8
#: Blocks per tile edge (a tile is one scene entity).
TILE = 4
BONE_PREFIX = "bone/"
FINAL_ID = "bone/final"
#: The materials' colours while the run goes (by the voxel on the material's side).
MATERIAL_RGBA = {1: (0.93, 0.9, 0.78, 1.0), 2: (0.96, 0.94, 0.86, 1.0), 3: (0.85, 0.72, 0.55, 1.0)}
_OTHER = (0.8, 0.8, 0.8, 1.0)

Mesh = tuple[np.ndarray, np.ndarray, np.ndarray]  # vertices (n, 3) m, triangles (m, 3), material (n,)


class BoneMesh:
    """The surface of a workpiece's grid, kept per block. `materials` is the grid at the start
    (uint8 codes, 0 empty), voxel (i, j, k) the cube from `origin_m` + (i, j, k) `voxel_m`."""

    def __init__(self, materials: np.ndarray, origin_m: np.ndarray, voxel_m: float):
        self.origin_m = np.asarray(origin_m, dtype=float).reshape(3)
        self.voxel_m = float(voxel_m)
        self.shape = tuple(int(n) for n in materials.shape)
        # The padded grid: index u is voxel u − 1; cells' lower corners run over [0, n + 1).
        self.padded = np.zeros(tuple(n + 2 for n in self.shape), dtype=np.uint8)
        self.padded[1:-1, 1:-1, 1:-1] = materials
        self._grid = np.array(materials, dtype=np.uint8, order="C")  # the grid unpadded, for `_changed`
        self.blocks_shape = tuple(-(-(n + 1) // BLOCK) for n in self.shape)
        self.meshes: dict[tuple[int, int, int], Mesh] = {}
        self._built: dict[tuple[int, int, int], bytes] = {}  # each tile's encoded entity
        self.remeshed = 0
        self._mesh_all()

    def _mesh_all(self) -> None:
        """Every block at once."""
        self._mesh_box(np.zeros(3, dtype=np.int64), np.array(self.blocks_shape, dtype=np.int64), None)

    def _mesh_box(self, lo: np.ndarray, hi: np.ndarray, only: set[tuple[int, int, int]] | None) -> None:
        """The blocks in [lo, hi) (block indices) meshed by one marching cubes over them (its
        per-call cost is most of a block's), each triangle given to the block of the cell it
        lies in (its centroid's); with `only`, just those blocks are replaced (the others in the
        box are as they were). The triangles are split into blocks at once, not block by block:
        a block's vertices are those its triangles use, in index order."""
        from skimage.measure import marching_cubes

        v0 = lo * BLOCK
        sub = self.padded[tuple(slice(int(v0[a]), int(hi[a]) * BLOCK + 1) for a in range(3))] != 0
        if only is not None:
            for b in only:
                self.meshes.pop(b, None)
            self.remeshed += len(only)
        if min(sub.shape) < 2 or not sub.any() or sub.all():
            return
        verts, tris, _, _ = marching_cubes(sub.astype(np.float32), level=0.5, gradient_direction="ascent", allow_degenerate=False)
        verts = verts + v0
        # The centroid as numpy's mean would sum it, without the (m, 3, 3) gather.
        block = np.floor((verts[tris[:, 0]] + verts[tris[:, 1]] + verts[tris[:, 2]]) / 3).astype(np.int64) // BLOCK
        nb = np.array(self.blocks_shape, dtype=np.int64)
        key = (block[:, 0] * nb[1] + block[:, 1]) * nb[2] + block[:, 2]
        order = np.argsort(key, kind="stable")
        tkey, tris = key[order], tris[order]
        keys, starts = np.unique(tkey, return_index=True)
        ends = np.append(starts[1:], len(order))
        # Each (block, vertex) pair once, sorted: a block's vertices, and each corner's index among them.
        nv = len(verts)
        pairs, corner = np.unique(np.repeat(tkey, 3) * nv + tris.reshape(-1), return_inverse=True)
        vstarts = np.searchsorted(pairs // nv, keys)
        vends = np.append(vstarts[1:], len(pairs))
        # Every block's vertices, materials and triangles (local indices) at once; a block's
        # mesh is a slice of them.
        positions, materials = self._vertices(verts)
        used = pairs % nv
        points, kinds = positions[used], materials[used]
        local = corner.reshape(-1, 3) - np.repeat(vstarts, ends - starts)[:, None]
        index = zip(*(x.tolist() for x in (keys // (nb[1] * nb[2]), (keys // nb[2]) % nb[1], keys % nb[2])), strict=True)
        for b, a, e, va, ve in zip(index, starts.tolist(), ends.tolist(), vstarts.tolist(), vends.tolist(), strict=True):
            if only is not None and b not in only:
                continue
            self.meshes[b] = (points[va:ve], local[a:e], kinds[va:ve])

    def _vertices(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vertices at padded indices `u`: base-frame positions and each vertex's material (it
        lies halfway between a solid voxel and an empty one: the solid one's)."""
        a, c = np.floor(u).astype(int), np.ceil(u).astype(int)
        ma, mc = self.padded[a[:, 0], a[:, 1], a[:, 2]], self.padded[c[:, 0], c[:, 1], c[:, 2]]
        return self.origin_m + (u - 1 + 0.5) * self.voxel_m, np.where(ma != 0, ma, mc)

    def update(self, materials: np.ndarray) -> set[tuple[int, int, int]]:
        """Takes the grid as it is now; re-meshes the blocks whose cells it changed and returns
        the tiles that hold them."""
        now = np.ascontiguousarray(materials, dtype=np.uint8)
        if now.shape != self.shape:
            raise ValueError(f"materials: a {now.shape} grid, this mesh's is {self.shape}")
        changed = _changed(self._grid.reshape(-1), now.reshape(-1))
        if len(changed) == 0:
            return set()
        self._grid.reshape(-1)[changed] = now.reshape(-1)[changed]
        u = np.column_stack(np.unravel_index(changed, self.shape)) + 1
        self.padded[u[:, 0], u[:, 1], u[:, 2]] = now.reshape(-1)[changed]
        # The cells holding voxel u have their lower corner at u − o, o in {0, 1}³: in block
        # u // BLOCK, and on an axis where u is a multiple of BLOCK the block before too. The
        # voxels' distinct (block, axes) first, by a flag each (thousands of voxels, tens of blocks).
        nb = np.array(self.blocks_shape, dtype=np.int64)
        base, edge = u // BLOCK, (u % BLOCK == 0).astype(np.int64)
        code = ((base[:, 0] * nb[1] + base[:, 1]) * nb[2] + base[:, 2]) * 8 + edge @ np.array([4, 2, 1])
        seen = np.zeros(int(nb.prod()) * 8, dtype=bool)
        seen[code] = True
        code = np.flatnonzero(seen)
        k, e = code // 8, code % 8
        base = np.column_stack((k // (nb[1] * nb[2]), (k // nb[2]) % nb[1], k % nb[2]))
        edge = np.column_stack((e >> 2, (e >> 1) & 1, e & 1))
        corners = np.vstack([base - np.array(o) * edge for o in np.ndindex(2, 2, 2)])
        corners = corners[np.all((corners >= 0) & (corners < nb), axis=1)]
        keys = np.unique((corners[:, 0] * nb[1] + corners[:, 1]) * nb[2] + corners[:, 2])
        corners = np.column_stack((keys // (nb[1] * nb[2]), (keys // nb[2]) % nb[1], keys % nb[2]))
        blocks = {(int(x), int(y), int(z)) for x, y, z in corners.tolist()}
        # One marching cubes over the changed blocks' box (the cutter's neighbourhood since the last look).
        self._mesh_box(corners.min(axis=0), corners.max(axis=0) + 1, blocks)
        return {(b[0] // TILE, b[1] // TILE, b[2] // TILE) for b in blocks}

    def tiles(self) -> set[tuple[int, int, int]]:
        return {(b[0] // TILE, b[1] // TILE, b[2] // TILE) for b in self.meshes}

    def tile_mesh(self, t: tuple[int, int, int]) -> Mesh | None:
        """The tile's blocks' meshes as one, the blocks in index order."""
        return _joined([m for b in np.ndindex(TILE, TILE, TILE) if (m := self.meshes.get((t[0] * TILE + b[0], t[1] * TILE + b[1], t[2] * TILE + b[2]))) is not None])

    def _tile_meshes(self, tiles: set[tuple[int, int, int]]) -> dict[tuple[int, int, int], Mesh | None]:
        """``tile_mesh`` of each of `tiles`: many at once by one pass over the blocks."""
        if len(tiles) < 8:
            return {t: self.tile_mesh(t) for t in tiles}
        parts: dict[tuple[int, int, int], list[Mesh]] = {t: [] for t in tiles}
        for b in sorted(self.meshes):
            if (got := parts.get((b[0] // TILE, b[1] // TILE, b[2] // TILE))) is not None:
                got.append(self.meshes[b])
        return {t: _joined(p) for t, p in parts.items()}

    def vertex_count(self) -> int:
        return sum(len(m[0]) for m in self.meshes.values())

    def entities(self, changed: set[tuple[int, int, int]], ns: int, everything: bool = False) -> tuple[list[bytes], list[SceneEntityDeletion]]:
        """The `changed` tiles' entities (encoded), built now in their materials' colours (a
        tile left without a surface is deleted); with `everything`, every tile's, the others as
        they were last built (an entity is built once per change)."""
        t, forever = timestamp(ns), Duration(sec=0, nsec=0)
        gone = []
        meshes = self._tile_meshes(changed)
        for tile in sorted(changed):
            mesh = meshes[tile]
            if mesh is None:
                self._built.pop(tile, None)
                gone.append(SceneEntityDeletion(timestamp=t, type=SceneEntityDeletionType.MatchingId, id=tile_id(tile)))
                continue
            verts, tris, mat = mesh
            kinds = np.unique(mat)
            if len(kinds) == 1:  # one material: one colour for the tile
                tri = scene_bytes.triangle_list(verts, tris, _colour(int(kinds[0])))
            else:
                tri = scene_bytes.triangle_list(verts, tris, rgba=_RGBA[mat])
            shell = SceneEntity(timestamp=t, frame_id=BASE_FRAME, id=tile_id(tile), lifetime=forever)
            self._built[tile] = scene_bytes.entity(shell, [tri])
        keys = sorted(self._built) if everything else sorted(k for k in changed if k in self._built)
        return [self._built[k] for k in keys], gone

    def update_message(self, changed: set[tuple[int, int, int]], ns: int, everything: bool = False) -> bytes:
        """The ``SceneUpdate`` of `entities`, encoded."""
        entities, deletions = self.entities(changed, ns, everything)
        return scene_bytes.scene_update(entities, deletions)


def _joined(parts: list[Mesh]) -> Mesh | None:
    """Block meshes as one (their vertices in turn, triangles re-indexed), or None for none."""
    if not parts:
        return None
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    return np.vstack([p[0] for p in parts]), np.vstack([p[1] + o for p, o in zip(parts, offsets, strict=True)]), np.concatenate([p[2] for p in parts])


def _changed(was: np.ndarray, now: np.ndarray) -> np.ndarray:
    """The flat indices where two uint8 grids differ, in order: compared 8 voxels to a word
    first (a cut changes a few thousand voxels of 10⁶, and a byte-wise pass over the whole
    grid and its box cost ms)."""
    n8 = len(was) // 8 * 8
    words = np.flatnonzero(was[:n8].view(np.uint64) != now[:n8].view(np.uint64))
    idx = (words[:, None] * 8 + np.arange(8)).reshape(-1)
    idx = np.concatenate([idx, np.arange(n8, len(was))])
    out: np.ndarray = idx[was[idx] != now[idx]]
    return out


def _colour(material: int) -> Color:
    r, g, b, a = MATERIAL_RGBA.get(material, _OTHER)
    return Color(r=r, g=g, b=b, a=a)


#: Each material code's colour, as rows of (r, g, b, a).
_RGBA = np.array([MATERIAL_RGBA.get(m, _OTHER) for m in range(256)], dtype=float)


def tile_id(tile: tuple[int, int, int]) -> str:
    return f"{BONE_PREFIX}{tile[0]},{tile[1]},{tile[2]}"


def final_message(vertices_m: np.ndarray, triangles: np.ndarray, rgba: np.ndarray, tiles: set[tuple[int, int, int]], ns: int) -> bytes:
    """The bone as the run left it, coloured per vertex (by the cut's distance past the plan;
    `rgba` 0-255): one entity, FINAL_ID, replacing the `tiles` shown during the run (deleted
    by id); the ``SceneUpdate`` encoded."""
    t, forever = timestamp(ns), Duration(sec=0, nsec=0)
    shell = SceneEntity(timestamp=t, frame_id=BASE_FRAME, id=FINAL_ID, lifetime=forever)
    entity = scene_bytes.entity(shell, [scene_bytes.triangle_list(vertices_m, triangles, rgba=np.asarray(rgba, dtype=float) / 255)])
    deletions = [SceneEntityDeletion(timestamp=t, type=SceneEntityDeletionType.MatchingId, id=tile_id(x)) for x in sorted(tiles)]
    return scene_bytes.scene_update([entity], deletions)


class BlockFeed:
    """The workpiece as the target's ``workpiece`` service leaves it (the real-time run, where
    the rig is another process's): the grid at the start, made from the scenario as the rig
    made it, with each sample's 8³ blocks written over it. A block arrives whole as it is now,
    so a lost sample (a gap in ``seq``, counted) is mended by the block's next one."""

    def __init__(self, materials: np.ndarray, origin_m: np.ndarray, voxel_m: float):
        self.materials = np.array(materials, dtype=np.uint8, copy=True)
        self.origin_m = np.asarray(origin_m, dtype=float).reshape(3)
        self.voxel_m = float(voxel_m)
        self.seq = 0
        self.lost = 0
        self.blocks = 0
        self.time_s = 0.0
        self.removed_m3 = 0.0
        #: Samples applied since the grid was last shown, and whether blocks of them are still to come.
        self.pending = False
        self.more = False

    def apply(self, sample: dict[str, object]) -> None:
        """One sample of ``ReaderPort.drain_workpiece``; ValueError when it is not this grid's."""
        dims = tuple(int(n) for n in sample["dims"])  # type: ignore[attr-defined]
        if dims != self.materials.shape:
            raise ValueError(f"workpiece sample of a {dims} grid, this run's is {self.materials.shape}")
        seq = int(sample["seq"])  # type: ignore[call-overload]
        if self.seq and seq > self.seq + 1:
            self.lost += seq - self.seq - 1
        self.seq = max(self.seq, seq)
        blocks = np.asarray(sample["blocks"], dtype=np.int64)
        voxels = np.asarray(sample["voxels"], dtype=np.uint8)
        n = np.array(self.materials.shape)
        for b, vox in zip(blocks.tolist(), voxels, strict=True):
            lo = np.array(b) * BLOCK
            e = np.minimum(BLOCK, n - lo)
            self.materials[lo[0] : lo[0] + e[0], lo[1] : lo[1] + e[1], lo[2] : lo[2] + e[2]] = vox[: e[0], : e[1], : e[2]]
        self.blocks += len(blocks)
        self.time_s = max(self.time_s, float(sample["time_s"]))  # type: ignore[arg-type]
        self.removed_m3 = float(sample["removed_m3"])  # type: ignore[arg-type]
        self.more = bool(sample["more"])
        self.pending = True

    def due(self) -> bool:
        """A whole set of changes has arrived since the grid was last shown."""
        return self.pending and not self.more
