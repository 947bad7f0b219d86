"""The cut's surface as a mesh (``knee-ctl export --mesh``): read back, its vertices on the cut
surface carry the distance past the plan that the summary's ``cut`` figures are made of; on
hand-built grids whose exact distance is known in closed form, and on 7.5.1's groove."""

from __future__ import annotations

import io
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl.cli.main import main
from knee_ctl.config.scenario import load
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.run_folder.cut_mesh import CutMesh, cut_mesh, write_mesh
from test_cut_measure import COMPENSATIONS, FLOOR, LATTICE_ERROR_MM, RADIUS, X0, Y0, block, column, cut, past_plan

SCENARIO = Path(str(resources.files("knee_ctl").joinpath("scenarios/cut_groove.toml")))


def exact_past(p: np.ndarray, comp) -> np.ndarray:
    """The column plan's exact distance past it at base-frame points (n, 3), m (as past_plan)."""
    rho = np.hypot(p[:, 0] - X0, p[:, 1] - Y0)
    below = np.maximum(FLOOR - p[:, 2], 0.0)
    if comp.kind == "ball":
        return np.hypot(np.maximum(rho - RADIUS, 0.0), below) - comp.radius_m
    return np.hypot(np.maximum(rho - RADIUS - comp.radius_m, 0.0), below)


def read_ply(path: Path) -> tuple[trimesh.Trimesh, np.ndarray]:
    mesh = trimesh.load(io.BytesIO(path.read_bytes()), file_type="ply", process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh, mesh.metadata["_ply_raw"]["vertex"]["data"]


def stats(d_mm: np.ndarray) -> tuple[float, float, float]:
    d = np.maximum(d_mm, 0.0)
    return float(d.max()), float(np.sqrt(np.mean(d**2))), float(np.percentile(d, 95))


@pytest.mark.parametrize("comp", COMPENSATIONS, ids=lambda c: c.kind)
def test_a_pocket_past_the_plan_reads_its_distance_at_every_cut_vertex(comp, tmp_path):
    g = block(0.2e-3)
    final = cut(g, past_plan(g, comp) <= 0.5e-3)
    mesh, figures = cut_mesh(g, final, column(), comp, 0.4e-3)
    # The cut surface is the measure's faces, one vertex each.
    assert mesh.cut.sum() == round(figures["cut_surface_mm2"] / 0.2**2)
    # Each vertex reads the plan's exact distance at its place, to the lattice's interpolation.
    p = mesh.vertices_m[mesh.cut]
    err_mm = np.abs(mesh.deviation_m[mesh.cut] - exact_past(p, comp)) * 1e3
    assert err_mm.max() <= LATTICE_ERROR_MM, err_mm.max()
    # The pocket's walls and floor lie 0.5 mm past the plan, to half a voxel.
    assert figures["overcut_max_mm"] == pytest.approx(0.5, abs=0.1 + LATTICE_ERROR_MM)
    # Written and read back: the same vertices, deviations and flags; closed, wound outward,
    # holding the material that was left (the surface cuts the voxels' corners: a few %).
    path = write_mesh(mesh, tmp_path / "cut.ply")
    back, v = read_ply(path)
    assert back.is_watertight and back.volume > 0
    assert back.volume == pytest.approx(np.count_nonzero(final.materials) * 0.2**3, rel=0.05)
    assert np.allclose(np.column_stack((v["x"], v["y"], v["z"])), mesh.vertices_m * 1e3, atol=1e-4)
    assert np.array_equal(v["cut"] == 1, mesh.cut)
    assert np.allclose(v["deviation_mm"], mesh.deviation_m * 1e3, atol=1e-5)
    # Past the plan reads red, the uncut surface grey.
    red = v["deviation_mm"] > 0.4
    assert red.any() and np.all(v["red"][red] > v["blue"][red])
    assert np.all(v["red"][~mesh.cut] == 200) and np.all(v["green"][~mesh.cut] == 200)


@settings(max_examples=12, deadline=None)
@given(margin_mm=st.floats(-0.4, 1.2), h_mm=st.sampled_from([0.2, 0.3, 0.4]), comp=st.sampled_from(COMPENSATIONS))
def test_the_mesh_holds_the_summarys_overcut_figures(margin_mm, h_mm, comp):
    """Whatever the cut, the cut vertices' deviations give the summary's max, rms and p95."""
    g = block(h_mm * 1e-3)
    final = cut(g, past_plan(g, comp) <= margin_mm * 1e-3)
    mesh, figures = cut_mesh(g, final, column(), comp, 0.4e-3)
    if not mesh.cut.any():
        assert figures["cut_surface_mm2"] == 0.0
        return
    mx, rms, p95 = stats(mesh.deviation_m[mesh.cut] * 1e3)
    assert (mx, rms, p95) == pytest.approx((figures["overcut_max_mm"], figures["overcut_rms_mm"], figures["overcut_p95_mm"]), abs=1e-4)


def test_an_uncut_workpiece_has_no_cut_surface():
    g = block(0.4e-3)
    mesh, figures = cut_mesh(g, g, column(), COMPENSATIONS[0], 0.4e-3)
    assert not mesh.cut.any() and np.all(mesh.deviation_m == 0) and figures["removed_mm3"] == 0
    assert len(mesh.triangles) > 0


@pytest.fixture(scope="module")
def groove(tmp_path_factory):
    out = tmp_path_factory.mktemp("groove_mesh")
    resolved = load(SCENARIO)
    return out, run_sim(resolved, resolved.duration_s, out)


@pytest.mark.slow
def test_export_writes_the_grooves_surface_with_the_summarys_deviation(groove, capsys):
    out, summary = groove
    assert main(["export", str(out), "--mesh", "ply"]) == 0
    assert capsys.readouterr().out.strip() == str(out / "cut.ply")
    mesh, v = read_ply(out / "cut.ply")
    c = summary["cut"]
    on = v["cut"] == 1
    h = c["measure"]["voxel_mm"]
    assert on.sum() == round(c["cut_surface_mm2"] / h**2)
    assert stats(v["deviation_mm"][on]) == pytest.approx((c["overcut_max_mm"], c["overcut_rms_mm"], c["overcut_p95_mm"]), abs=1e-4)
    # The groove's cut vertices span its 133–172.5 mm in x, in mm in the base frame.
    x = v["x"][on]
    assert x.min() == pytest.approx(133.0, abs=2 * h) and x.max() == pytest.approx(172.5, abs=2 * h)
    assert mesh.is_watertight and mesh.volume > 0
    # STL: the same surface without the per-vertex data.
    assert main(["export", str(out), "--mesh", "stl"]) == 0
    stl = trimesh.load(io.BytesIO((out / "cut.stl").read_bytes()), file_type="stl")
    assert len(stl.faces) == len(mesh.faces) and stl.volume == pytest.approx(mesh.volume, rel=1e-4)


@pytest.mark.slow
def test_export_without_flags_writes_the_mesh_of_a_folder_that_has_a_workpiece(groove, capsys):
    out, _ = groove
    (out / "cut.ply").unlink(missing_ok=True)
    assert main(["export", str(out)]) == 0
    assert str(out / "cut.ply") in capsys.readouterr().out.split()


def test_export_mesh_of_a_run_without_a_workpiece_is_one_line_and_exit_2(tmp_path, capsys):
    # The built-in scenario: eq. 6.18's cutting, no workpiece.
    assert main(["sim", "--duration", "0.2", "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    assert main(["export", str(tmp_path / "run"), "--mesh", "ply"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "workpiece.npz" in err[0] and 'model = "material"' in err[0], err


def test_write_mesh_refuses_another_format(tmp_path):
    mesh = CutMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), np.zeros(3, dtype=bool), np.zeros(3))
    with pytest.raises(ValueError, match="ply or stl"):
        write_mesh(mesh, tmp_path / "cut.obj")


@pytest.mark.slow
def test_summary_and_mesh_agree_with_the_folders_summary(groove):
    out, summary = groove
    assert json.loads((out / "summary.json").read_text())["cut"]["overcut_max_mm"] == summary["cut"]["overcut_max_mm"]


@pytest.mark.slow
def test_the_report_shows_the_cut_with_the_summarys_figures(groove):
    """cut.png: drawn from the cut surface's faces, its figures (in its PNG text, and in the
    report's caption) the summary's; the page embeds it."""
    import re

    from knee_ctl.run_folder.cut_plot import drawn_figures
    from knee_ctl.run_folder.report import write_report

    out, summary = groove
    page = write_report(out).read_text()
    png = out / "cut.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 30_000
    c = summary["cut"]
    drawn = drawn_figures(png)
    assert drawn is not None
    assert int(drawn["faces"]) == round(c["cut_surface_mm2"] / c["measure"]["voxel_mm"] ** 2)
    for k in ("overcut_max_mm", "overcut_rms_mm", "overcut_p95_mm"):
        assert float(drawn[k]) == pytest.approx(c[k], abs=1e-4), k
    caption = re.search(r"<figcaption>cut\.png: ([^<]*)</figcaption>", page)
    assert caption is not None
    numbers = [float(x) for x in re.findall(r"(?:max|rms|p95) ([0-9.]+) mm", caption.group(1))]
    assert numbers == pytest.approx([c["overcut_max_mm"], c["overcut_rms_mm"], c["overcut_p95_mm"]], abs=1e-4)
    assert page.count('<img src="data:image/png;base64,') == 5  # xy, force, gains, timing and the cut
