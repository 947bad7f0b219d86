"""The cost of a mesh workpiece before the first tick (docs/bone.md, A workpiece from a mesh):
the shipped ``scenarios/meshes/tibial_plateau.ply`` placed as ``bone_mesh.toml`` places it,
voxelised with its 1.5 mm shell at 0.4 and 0.2 mm (wall and CPU time, and the peak of the
memory numpy allocated, by tracemalloc), then taken from a fresh cache (the HMAC, the header,
the inflation, 8,192 voxels checked against the exact distance, the rig's file written), and
the grid against the mesh: its volume against trimesh's, its shell's against area × depth.

Run: ``python -m bench.mesh_workpiece`` (prints JSON).
"""

from __future__ import annotations

import json
import tempfile
import time
import tracemalloc
from pathlib import Path

import knee_ctl
from knee_ctl.config.mesh_workpiece import CANCELLOUS, CORTICAL, layout, place, voxelise
from knee_ctl.config.workpiece_cache import MeshWorkpiece, materialise

PLATEAU = Path(knee_ctl.__file__).parent / "scenarios" / "meshes" / "tibial_plateau.ply"
POSITION_M = (0.148, 0.157, -0.0005)
SHELL_M = 1.5e-3


def measure(voxel_m: float) -> dict[str, float | list[int]]:
    mesh = place(PLATEAU, 1e-3, POSITION_M, (0.0, 0.0, 0.0))
    origin, dims = layout(mesh.bounds[0], mesh.bounds[1], voxel_m)
    tracemalloc.start()
    wall, cpu = time.perf_counter(), time.process_time()
    grid = voxelise(mesh, voxel_m, SHELL_M)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    w = MeshWorkpiece(mesh, voxel_m, SHELL_M, CANCELLOUS, origin, dims)
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        materialise(w, cache)
        cached = time.perf_counter()
        _, _, hit = materialise(w, cache)
        cached = time.perf_counter() - cached
        stored = sum(p.stat().st_size for p in cache.glob("workpiece-*.bin"))
    assert hit
    solid = (grid.materials != 0).sum() * voxel_m**3
    shell = (grid.materials == CORTICAL).sum() * voxel_m**3
    return {
        "dims": list(dims),
        "grid_mb": grid.materials.size / 1e6,
        "voxelise_s": round(wall, 3),
        "voxelise_cpu_s": round(cpu, 3),
        "voxelise_peak_mb": round(peak / 1e6, 1),
        "from_cache_s": round(cached, 3),
        "cached_kb": round(stored / 1e3, 1),
        "volume_error": round(solid / mesh.volume - 1.0, 5),
        "shell_error": round(shell / (mesh.area * SHELL_M) - 1.0, 4),
    }


def main() -> None:
    print(json.dumps({f"{h * 1e3:g} mm": measure(h) for h in (0.4e-3, 0.2e-3)}, indent=2))


if __name__ == "__main__":
    main()
