"""knee_ctl.tools: calibration (Appendix B), sweeps (local processes and Dask), and the
Python reference of the sampled inner loop's stability."""

from __future__ import annotations

import csv
import json
import math
import re
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

from knee_ctl import _native
from knee_ctl.arm.rig_model import decode_rig
from knee_ctl.calibration import force_sensor as cal
from knee_ctl.cli.main import main as cli_main
from knee_ctl.recording.mcap_reader import read_recording
from knee_ctl.tools import stability_reference as st
from knee_ctl.tools.sweep import SweepError, SweepRunError, parse_grid_arg, parse_value, split_values, sweep


def run_cli(argv: list[str]) -> int:
    """The command as a user runs it: the whole parser, its common flags and its checks of --out."""
    return cli_main(argv)


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


# ---------------------------------------------------------------------------------------
# Calibration


def test_thesis_method_reproduces_b4():
    fit = cal.fit_xy(cal.read_table(None, "xy"))
    k, v = fit.k, fit.offset
    b4k, b4v = np.array(cal.THESIS_B4["k_xy_gw_per_code"]), np.array(cal.THESIS_B4["offset_xy_gw"])
    assert fit.rows == 68
    # k11, k12 and v_x to the printed precision.
    assert abs(k[0, 0] - b4k[0, 0]) <= 5e-4 and abs(k[0, 1] - b4k[0, 1]) <= 5e-4
    assert abs(v[0] - b4v[0]) <= 5e-3
    # k21 within 0.001 and k22 within 0.0025 of the print (both inside the data's standard error).
    assert abs(k[1, 0] - b4k[1, 0]) <= 1e-3
    assert abs(k[1, 1] - b4k[1, 1]) <= 2.5e-3
    # v_y is not reproduced: 0.508 against the printed 0.67 (NOTES says why); pin what the data give.
    assert v[1] == pytest.approx(0.5077, abs=5e-4)
    assert b4v[1] - v[1] == pytest.approx(0.162, abs=1e-3)
    # B.2's inverse really is the inverse.
    assert np.allclose(fit.inverse["a_code_per_gw"] @ k, np.eye(2))


def test_thesis_method_reproduces_b6_numbers_as_v_on_f():
    fit = cal.fit_z(cal.read_table(None, "z"))
    a, c = fit.inverse["slope_code_per_gw"], fit.inverse["intercept_code"]
    assert fit.rows == 54
    assert round(a, 3) == cal.THESIS_B6["slope"] and round(c, 3) == cal.THESIS_B6["intercept"]
    # The forward model the rig file needs: F_z = (V_z − c)/a.
    assert float(fit.k) == pytest.approx(1 / a) and float(fit.offset) == pytest.approx(-c / a)
    assert float(fit.k) == pytest.approx(1.1059, abs=1e-4) and float(fit.offset) == pytest.approx(3.333, abs=1e-3)
    # B.6 read as printed (F_z = 0.904 V_z − 3.014) reads the table's own 1000 gw as 810 gw.
    t = cal.read_table(None, "z")
    at_1000 = t["vz_code"][t["fz_gw"] == 1000]
    assert at_1000.tolist() == [903, 895]
    assert np.mean(0.904 * at_1000 - 3.014) == pytest.approx(810, abs=1)
    assert np.mean(float(fit.k) * at_1000 + float(fit.offset)) == pytest.approx(1000, abs=5)
    assert np.max(np.abs(fit.residuals_gw)) < 10.0


def test_direct_method_has_the_smaller_force_residuals_and_lands_further_from_b4():
    t = cal.read_table(None, "xy")
    thesis, direct = cal.fit_xy(t, "thesis"), cal.fit_xy(t, "direct")
    assert np.sum(direct.residuals_gw**2) <= np.sum(thesis.residuals_gw**2)
    b4k = np.array(cal.THESIS_B4["k_xy_gw_per_code"])
    assert np.abs(direct.k - b4k).max() > np.abs(thesis.k - b4k).max()
    assert direct.k[1, 0] == pytest.approx(-0.0783, abs=5e-4) and direct.k[1, 1] == pytest.approx(1.7422, abs=5e-4)
    # Least squares: the residuals are orthogonal to the regressors.
    X = np.column_stack((t["vx_code"], t["vy_code"], np.ones(len(t))))
    assert np.allclose(X.T @ direct.residuals_gw, 0, atol=1e-6)


def test_toml_snippet_is_a_valid_io_force_table():
    c = cal.calibrate()
    snippet = cal.rig_toml(c)
    table = tomllib.loads(snippet)["io"]["force"]
    assert set(table) == {"k_xy_gw_per_code", "offset_xy_gw", "k_z_gw_per_code", "offset_z_gw"}
    assert np.allclose(table["k_xy_gw_per_code"], c.xy.k, rtol=1e-5)
    assert table["k_z_gw_per_code"] == pytest.approx(1.10585, rel=1e-5)
    # Pasted into the thesis rig file in place of its [io.force] (keeping z_coupling), the rig parses.
    rig = _native.default_rig_toml()
    start = rig.index("[io.force]")
    end = rig.index("\n[", start + 1)
    coupling = re.search(r"^z_coupling.*$", rig[start:end], re.M).group(0)
    parsed = json.loads(_native.parse_rig(rig[:start] + snippet + coupling + "\n" + rig[end:]))
    assert parsed["io"]["force"]["k_z_gw_per_code"] == pytest.approx(1.10585, rel=1e-5)
    assert parsed["io"]["force"]["offset_xy_gw"] == pytest.approx(c.xy.offset.tolist(), rel=1e-5)


def test_shipped_tables_have_units_in_their_headers():
    for kind, cols in (("xy", cal.XY_COLUMNS), ("z", cal.Z_COLUMNS)):
        text = cal.shipped_table(kind)
        header = next(line for line in text.splitlines() if not line.startswith("#"))
        assert set(cols) <= set(header.split(","))
        assert all(c.endswith(("_gw", "_code")) for c in cols)
    t = cal.read_table(None, "xy")
    assert sorted(set(t["fx_gw"][t["fy_gw"] == 0])) == [65 + 50 * i for i in range(15)] + [1065, 1165]


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


XY_OK = "fx_gw,fy_gw,vx_code,vy_code\n" + "".join(f"{f},0,{f * 0.56:.0f},{f * 0.02:.0f}\n" for f in (100, 200, 300)) + "".join(f"0,{f},{f * 0.01:.0f},{f * 0.57:.0f}\n" for f in (100, 200, 300))


@pytest.mark.parametrize(
    "text, kind, method, pattern",
    [
        ("fx_gw,fy_gw,vx_code\n1,0,1\n", "xy", "thesis", r"missing column\(s\) vy_code"),
        ("fz_gw\n1\n2\n3\n", "z", "thesis", r"missing column\(s\) vz_code"),
        ("fz_gw,vz_code\n50,46\n100,abc\n150,132\n", "z", "thesis", r"line 3, column vz_code: 'abc' is not a number"),
        ("fz_gw,vz_code\n50,46\n100,nan\n150,132\n", "z", "thesis", r"line 3, column vz_code: 'nan' must be finite"),
        ("fz_gw,vz_code\n50,46\n100\n", "z", "thesis", r"line 3: 1 values for 2 columns"),
        ("fz_gw,vz_code\n50,46\n100,88\n", "z", "thesis", r"too few rows: the z-axis fit needs at least 3 rows, found 2"),
        ("# only a comment\n\n", "z", "thesis", r"no header line"),
        ("fz_gw,vz_code\n50,46\n50,47\n50,45\n", "z", "thesis", r"singular fit: every row of the table has the same force"),
        ("fz_gw,vz_code\n50,46\n100,46\n150,46\n", "z", "direct", r"singular fit: every row has the same vz_code"),
        ("fz_gw,vz_code\n50,46\n100,46\n150,46\n", "z", "thesis", r"singular fit: vz_code does not change"),
        (XY_OK.replace("300,0,", "300,5,"), "xy", "thesis", r"line 4: fx_gw and fy_gw are both non-zero"),
        (
            "fx_gw,fy_gw,vx_code,vy_code\n100,0,56,2\n200,0,112,4\n0,100,1,57\n0,200,2,114\n0,300,3,171\n",
            "xy",
            "thesis",
            r"too few rows: the thesis's method needs at least 3 pure-Fx \(fy_gw = 0\) rows, found 2",
        ),
        ("fx_gw,fy_gw,vx_code,vy_code\n100,0,56,2\n100,0,57,2\n100,0,55,3\n0,100,1,57\n0,200,2,114\n0,300,3,171\n", "xy", "thesis", r"singular fit: every row of the pure-Fx rows has the same force"),
        ("fx_gw,fy_gw,vx_code,vy_code\n100,0,56,2\n200,0,112,4\n", "xy", "direct", r"too few rows: the 2-D least squares needs at least 4 rows, found 2"),
        ("fx_gw,fy_gw,vx_code,vy_code\n100,0,56,2\n200,0,112,4\n300,0,168,6\n400,0,224,8\n", "xy", "direct", r"singular fit: the readings \(vx_code, vy_code, 1\) are linearly dependent"),
        # Both bridges read the same whatever the direction: A of B.2 has equal columns.
        ("fx_gw,fy_gw,vx_code,vy_code\n" + "".join(f"{f},0,{f // 2},{f // 2}\n0,{f},{f // 2},{f // 2}\n" for f in (100, 200, 300)), "xy", "thesis", r"singular fit: the matrix A of B.2"),
    ],
)
def test_bad_tables_are_refused_with_a_named_error(tmp_path, text, kind, method, pattern):
    p = _write(tmp_path, "t.csv", text)
    with pytest.raises(cal.CalibrationError, match=pattern) as e:
        (cal.fit_xy if kind == "xy" else cal.fit_z)(cal.read_table(p, kind), method)
    assert str(p) in str(e.value)


def test_a_good_small_table_fits(tmp_path):
    fit = cal.fit_xy(cal.read_table(_write(tmp_path, "ok.csv", XY_OK), "xy"))
    assert fit.rows == 6 and np.all(np.isfinite(fit.k))


def test_calibrate_cli(tmp_path, capsys):
    assert run_cli(["calibrate"]) == 0
    out = capsys.readouterr().out
    assert "[io.force]" in out and "B.4" in out and "B.6" in out and "residuals" in out
    assert run_cli(["calibrate", "--toml"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("[io.force]") and tomllib.loads(out)["io"]["force"]["k_xy_gw_per_code"][0][0] == pytest.approx(1.78076, abs=1e-5)
    assert run_cli(["calibrate", "--json", "--method", "direct"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["xy"]["residuals_gw"]) == 68 and d["z"]["method"] == "direct"
    bad = _write(tmp_path, "bad.csv", "fx_gw,fy_gw,vx_code\n1,0,1\n")
    assert run_cli(["calibrate", "--x-table", str(bad)]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith("knee-ctl calibrate: --x-table:") and "vy_code" in line
    assert run_cli(["calibrate", "--z-table", str(tmp_path / "missing.csv")]) == 2
    assert one_line(capsys.readouterr().err).startswith("knee-ctl calibrate: --z-table:")


# ---------------------------------------------------------------------------------------
# Sweeps

GRID = {"rates.ts1_ms": [5.0, 10.0], "hand.force_n": [5.0, 10.0]}
EXPECTED = [(5.0, 5.0), (5.0, 10.0), (10.0, 5.0), (10.0, 10.0)]


def _check_rows(rows: list[dict], out: Path) -> None:
    assert [(r["rates.ts1_ms"], r["hand.force_n"]) for r in rows] == EXPECTED
    assert [r["case"] for r in rows] == [0, 1, 2, 3]
    for r in rows:
        assert r["error"] is None, r["error"]
        assert r["warnings"] == []
        assert r["max_penetration_mm"] >= 0 and r["mean_free_zone_speed_mm_s"] > 0 and r["real_time_factor"] > 0
        assert r["safe_state_causes"][-1] == "stop"  # the end of the run
        summary = json.loads((Path(r["run_dir"]) / "summary.json").read_text())
        assert summary["duration_s"] == pytest.approx(0.5, abs=1e-3)
        assert summary["ts1_s"] == pytest.approx(r["rates.ts1_ms"] * 1e-3)
        assert summary["max_penetration_mm"] == r["max_penetration_mm"]
        scenario = json.loads((Path(r["run_dir"]) / "scenario.json").read_text())
        assert scenario["hand"]["force_n"] == r["hand.force_n"]
        assert scenario["peripherals"]["can"] == "none"
    saved = json.loads((out / "sweep.json").read_text())
    assert saved["rows"] == rows and saved["grid"] == GRID
    with (out / "sweep.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [(float(r["rates.ts1_ms"]), float(r["hand.force_n"])) for r in table] == EXPECTED
    assert all(r["safe_state_causes"].endswith("stop") for r in table)


@pytest.mark.slow
def test_sweep_local_processes(tmp_path):
    seen = []
    rows = sweep(None, GRID, 0.5, 2, tmp_path, progress=lambda done, total, row: seen.append((done, total)))
    _check_rows(rows, tmp_path)
    assert sorted(seen) == [(1, 4), (2, 4), (3, 4), (4, 4)]
    # Each case records its own run.mcap, named in sweep.json.
    named = [r["recording"] for r in json.loads((tmp_path / "sweep.json").read_text())["rows"]]
    assert len(set(named)) == 4 and all(Path(p).is_file() and read_recording(p).count("/knee/state") > 0 for p in named)
    # The grid reaches the runs: a harder push moves the cutter faster through zone I.
    assert rows[1]["mean_free_zone_speed_mm_s"] > rows[0]["mean_free_zone_speed_mm_s"]


@pytest.mark.slow
def test_sweep_on_a_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        rows = sweep(None, GRID, 0.5, None, tmp_path, scheduler=cluster.scheduler_address)
    _check_rows(rows, tmp_path)
    assert json.loads((tmp_path / "sweep.json").read_text())["executor"].startswith("tcp://127.0.0.1:")


def test_sweep_validates_at_the_edge(tmp_path):
    with pytest.raises(SweepError, match=r"grid key 'hand\.forcee': not a scenario field .*forcee") as e:
        sweep(None, {"hand.forcee": [1.0]}, 0.5, 1, tmp_path)
    assert e.value.option == "grid"
    with pytest.raises(SweepError, match=r"grid key 'rate\.ts1_ms': not a scenario field .*rate"):
        sweep(None, {"rate.ts1_ms": [5.0]}, 0.5, 1, tmp_path)
    with pytest.raises(SweepError, match=r"grid key 'hand\.model\.x': hand\.model is a value"):
        sweep(None, {"hand.model.x": [1]}, 0.5, 1, tmp_path)
    with pytest.raises(SweepError, match=r"case 1 \(rates\.ts1_ms=0\.5\): rates: Ts2 = 625 µs is not shorter than Ts1 = 0\.5 ms"):
        sweep(None, {"rates.ts1_ms": [5.0, 0.5]}, 0.5, 1, tmp_path)
    with pytest.raises(SweepError, match=r"grid key 'hand\.force_n': the list of values is empty"):
        sweep(None, {"hand.force_n": []}, 0.5, 1, tmp_path)
    with pytest.raises(SweepError, match="grid: give at least one key"):
        sweep(None, {}, 0.5, 1, tmp_path)
    with pytest.raises(SweepError, match="duration_s") as e:
        sweep(None, GRID, -1.0, 1, tmp_path)
    assert e.value.option == "duration"
    with pytest.raises(SweepError, match="workers") as e:
        sweep(None, GRID, 0.5, 0, tmp_path)
    with pytest.raises(SweepError, match=re.escape("tcp://127.0.0.1:8786")) as e:
        sweep(None, GRID, 0.5, 1, tmp_path, scheduler="localhost")
    assert e.value.option == "scheduler"
    with pytest.raises(SweepError, match="cannot be read") as e:
        sweep(tmp_path / "none.toml", GRID, 0.5, 1, tmp_path)
    assert e.value.option == "scenario"
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = -1\n[constraint]\ntype='circle'\nradius_mm=20.0\nzone2_width_mm=10.0\n[strategy]\nname='implicit-joint'\n")
    with pytest.raises(SweepError, match="seed") as e:
        sweep(bad, {"hand.force_n": [5.0]}, 0.5, 1, tmp_path)
    assert e.value.option == "scenario"
    assert not (tmp_path / "sweep.json").exists()  # nothing ran


def test_sweep_without_distributed_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed → ImportError
    with pytest.raises(SweepError, match=r"pip install 'dask\[distributed\]'") as e:
        sweep(None, GRID, 0.5, 1, tmp_path, scheduler="tcp://127.0.0.1:8786")
    assert e.value.option == "scheduler"


def test_sweep_with_an_unreachable_scheduler(tmp_path):
    pytest.importorskip("distributed")
    with pytest.raises(SweepRunError, match=r"tcp://127\.0\.0\.1:9: cannot connect to the Dask scheduler"):
        sweep(None, {"hand.force_n": [5.0]}, 0.2, None, tmp_path, scheduler="tcp://127.0.0.1:9", connect_timeout_s=0.5)


def test_grid_arguments():
    assert parse_grid_arg("rates.ts1_ms=5,10") == ("rates.ts1_ms", [5, 10])
    assert parse_grid_arg("strategy.kp_boundary=[1350,1350,40000],[900, 900, 40000]") == ("strategy.kp_boundary", [[1350, 1350, 40000], [900, 900, 40000]])
    assert parse_grid_arg('strategy.name=implicit-joint,"implicit-cartesian"') == ("strategy.name", ["implicit-joint", "implicit-cartesian"])
    assert parse_grid_arg("safety.gain_bounds=warn") == ("safety.gain_bounds", ["warn"])
    assert parse_value("true") is True and parse_value("2.5") == 2.5
    assert split_values('[1,2],"a,b",3') == ["[1,2]", '"a,b"', "3"]
    for bad, msg in (("ts1_ms", "KEY=V1,V2"), ("=5", "KEY=V1,V2"), ("a..b=1", "dotted path"), ("a=1,,2", "empty value"), ("a=[1", "not a TOML value")):
        with pytest.raises(SweepError, match=msg):
            parse_grid_arg(bad)


@pytest.mark.parametrize(
    "argv, flag, text",
    [
        (["sweep"], "--grid", "give at least one"),
        (["sweep", "--grid", "hand.forcee=1"], "--grid", "hand.forcee"),
        (["sweep", "--grid", "hand.force_n=1", "--grid", "hand.force_n=2"], "--grid", "given twice"),
        (["sweep", "--grid", "hand.force_n=1", "--duration", "soon"], "--duration", "not a number"),
        (["sweep", "--grid", "hand.force_n=1", "--duration", "-2"], "--duration", "positive"),
        (["sweep", "--grid", "hand.force_n=1", "--workers", "two"], "--workers", "whole number"),
        (["sweep", "--grid", "hand.force_n=1", "--scheduler", "nowhere"], "--scheduler", "tcp://"),
        (["sweep", "--grid", "hand.force_n=1", "--scenario", "/no/such.toml"], "--scenario", "cannot be read"),
    ],
)
def test_sweep_cli_refuses_bad_options_with_one_line(capsys, tmp_path, argv, flag, text):
    assert run_cli([*argv, "--out", str(tmp_path)]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith(f"knee-ctl sweep: {flag}:") and text in line


def test_help_texts(capsys):
    for cmd in ("calibrate", "sweep"):
        with pytest.raises(SystemExit) as e:
            run_cli([cmd, "--help"])
        assert e.value.code == 0
        out = capsys.readouterr().out
        assert "usage: knee-ctl " + cmd in out and ("--x-table" in out if cmd == "calibrate" else "--scheduler" in out)


# ---------------------------------------------------------------------------------------
# Stability: the numpy reference of knee-stability

M2, KP, KD = 0.013162, 1350.0, 10.8  # joint 2 of the thesis's arm, 7.3.1's boundary gains


def _z0(p: st.LoopParams) -> list[float]:
    return [1e-3, 0.3, -2e-3] + ([-0.2] if p.velocity_filter_hz else []) + [0.05 * (i + 1) for i in range(p.delay_samples)]


@pytest.mark.parametrize("viscous", [0.0, 1.86])
@pytest.mark.parametrize("ts2", [250e-6, 625e-6, 2e-3, 5e-3])
@pytest.mark.parametrize("kp, kd", [(100.0, 2.7), (KP, KD)])
@pytest.mark.parametrize("delay, fc", [(1, None), (0, None), (1, 150.0)])
def test_reference_agrees_with_the_time_domain_simulation(viscous, ts2, kp, kd, delay, fc):
    p = st.LoopParams(M2, viscous, kp, kd, ts2, delay, fc)
    rho = st.spectral_radius(p)
    traj = st.simulate(p, _z0(p), samples=2000, substeps=10)
    assert traj.growth_per_sample() == pytest.approx(rho, rel=5e-4)
    if abs(rho - 1) > 5e-3:
        assert (traj.final_ratio() < 1) == (rho < 1) == st.is_stable(p)


def test_reference_closed_forms():
    # K_d = 0, B = 0, no delay: ρ = √(1 + K_p T²/2M) > 1 (the undamped sampled spring).
    for kp, t in ((KP, 625e-6), (10.0, 1e-3)):
        p = st.LoopParams(M2, 0.0, kp, 0.0, t, delay_samples=0)
        assert st.spectral_radius(p) == pytest.approx(math.sqrt(1 + kp * t * t / (2 * M2)), rel=1e-12)
        assert not st.is_stable(p)
    # ZOH: the double integrator exactly, and continuity in B.
    phi, gamma = st.zoh(0.5, 0.0, 0.01)
    assert np.array_equal(phi, [[1.0, 0.01], [0.0, 1.0]]) and gamma == pytest.approx([1e-4, 0.02], rel=1e-15)
    phi_b, gamma_b = st.zoh(0.5, 1e-9, 0.01)
    assert np.allclose(phi_b, phi, atol=1e-10) and np.allclose(gamma_b, gamma, rtol=1e-8)


def test_fig_6_11_and_ts2_limit():
    p = st.LoopParams(M2, 0.0, KP, KD, 625e-6)
    assert st.is_stable(p)
    assert not st.is_stable(st.LoopParams(M2, 0.0, KP, KD, 5e-3))
    t_max = st.max_stable_ts2(p, 10e-3, 400)
    assert t_max == pytest.approx(0.860e-3, abs=2e-6)
    grid = st.stability_map(M2, 0.0, [625e-6, 5e-3], [0.0, KP], [KD])
    assert grid.shape == (2, 2, 1) and grid[0, 1, 0] < 1 < grid[1, 1, 0]


def test_reference_refuses_bad_parameters():
    with pytest.raises(st.StabilityError, match="inertia"):
        st.spectral_radius(st.LoopParams(0.0, 0.0, KP, KD, 1e-3))
    with pytest.raises(st.StabilityError, match="ts2"):
        st.spectral_radius(st.LoopParams(M2, 0.0, KP, KD, float("nan")))
    with pytest.raises(st.StabilityError, match="delay_samples"):
        st.spectral_radius(st.LoopParams(M2, 0.0, KP, KD, 1e-3, delay_samples=-1))
    with pytest.raises(st.StabilityError, match="z0"):
        st.simulate(st.LoopParams(M2, 0.0, KP, KD, 1e-3), [0, 0, 0, 0])


def test_the_stability_map_in_rust_agrees_with_the_python_reference():
    """knee-ctl stability's map (Rust, faer) against the numpy reference of the same loop."""

    from knee_ctl.tools import stability_reference as ref
    from knee_ctl.tools.stability_map import stability_map

    ts2, kp, kd = [0.000625, 0.002, 0.005], [400.0, 1350.0], [2.7, 10.8]
    rho = stability_map(0.0132, 0.0, ts2, kp, kd, delay_samples=1)
    for i, t in enumerate(ts2):
        for j, p in enumerate(kp):
            for k, d in enumerate(kd):
                expect = ref.spectral_radius(ref.LoopParams(inertia=0.0132, viscous=0.0, kp=p, kd=d, ts2=t, delay_samples=1))
                assert rho[i, j, k] == pytest.approx(expect, rel=1e-9)
    assert rho[0, 1, 1] < 1.0 < rho[2, 1, 1], "Fig. 6.11: stable at 625 µs, unstable at Ts2 = Ts1 = 5 ms"


def test_identify_recovers_the_rig_files_values_within_5_percent():
    from knee_ctl.tools.identify import identify_simulated

    est, truth = identify_simulated()
    for key, value in (("j_kg_m2", est.j_kg_m2), ("b_nm_s_per_rad", est.b_nm_s_per_rad), ("tau_f_nm", est.tau_f_nm)):
        assert value == pytest.approx(truth[key], rel=0.05), key


def test_identify_at_the_thesis_gain_keeps_the_dac_in_range_and_recovers_the_rig():
    """K_p = 4000 controller units = 540 N·m/rad (4.2.1): the steps are sized to the DAC."""
    from knee_ctl.tools.identify import identify_simulated

    said: list[str] = []
    est, truth = identify_simulated(540.0, progress=said.append)
    for key, value in (("j_kg_m2", est.j_kg_m2), ("b_nm_s_per_rad", est.b_nm_s_per_rad), ("tau_f_nm", est.tau_f_nm)):
        assert value == pytest.approx(truth[key], rel=0.05), key
    assert len(said) == 3 and said[0].startswith("step 1 of 2")


def test_identify_refuses_a_gain_it_cannot_step_and_a_log_without_a_step(tmp_path):
    import numpy as np

    from knee_ctl.cli.main import main
    from knee_ctl.thesis.one_dof import OneDofCase, run
    from knee_ctl.tools.identify import IdentifyError, identify_log, identify_simulated
    from knee_ctl.wire.messages import STATE_COLUMNS

    with pytest.raises(IdentifyError, match="encoder counts"):
        identify_simulated(5000.0)
    with pytest.raises(IdentifyError, match="stiction"):
        identify_simulated(1.0)
    # A recorded step from rest (the one-link rig's telemetry, written as a run's) is fitted ...
    case = OneDofCase(kp=100.0, kd=0.0, ts2_s=200e-6, dt_s=2e-3, theta_d_rad=0.1, friction=True, ideal_io=False, duration_s=0.4)
    tel = run(case)
    (tmp_path / "step").mkdir()
    np.savez(tmp_path / "step" / "telemetry.npz", columns=np.array(STATE_COLUMNS), data=tel)
    est = identify_log(tmp_path / "step", 100.0)
    assert est.j_kg_m2 == pytest.approx(0.023, rel=0.1)
    # ... a log whose θ_d does not step, or moves, is refused with the reason.
    flat = tel.copy()
    flat[:, STATE_COLUMNS.index("q_d0")] = flat[0, STATE_COLUMNS.index("q0")]
    (tmp_path / "flat").mkdir()
    np.savez(tmp_path / "flat" / "telemetry.npz", columns=np.array(STATE_COLUMNS), data=flat)
    with pytest.raises(IdentifyError, match="does not step"):
        identify_log(tmp_path / "flat", 100.0)
    ramp = tel.copy()
    ramp[:, STATE_COLUMNS.index("q_d0")] = np.linspace(0.0, 0.1, len(ramp))
    (tmp_path / "ramp").mkdir()
    np.savez(tmp_path / "ramp" / "telemetry.npz", columns=np.array(STATE_COLUMNS), data=ramp)
    with pytest.raises(IdentifyError, match="not one step"):
        identify_log(tmp_path / "ramp", 100.0)
    assert main(["identify", "--log", str(tmp_path / "flat")]) == 2


def test_stability_plots_one_value_per_axis_and_says_what_its_edge_means(tmp_path):
    from matplotlib.image import imread

    from knee_ctl.cli.main import main
    from knee_ctl.cli.thesis import stability_sentence

    assert main(["stability", "--ts2-us", "625", "--kp", "1350", "--kd", "10.8", "--out", str(tmp_path / "one")]) == 0
    assert imread(tmp_path / "one" / "stability.png").shape[0] > 100
    assert main(["stability", "--ts2-us", "5000,100", "--kp", "3000,100", "--kd", "2.7", "--out", str(tmp_path / "two")]) == 0
    assert stability_sentence([100, 625, 5000], [True, True, False]) == "stable for Ts2 up to 625 µs, unstable from 5000 µs"
    assert stability_sentence([100, 625], [False, False]).startswith("unstable at every Ts2 tried (100–625 µs)")
    assert stability_sentence([625], [True]) == "stable at every Ts2 tried (625 µs)"
    assert stability_sentence([100, 625, 5000], [True, False, True]) == "stable at Ts2 = 100, 5000 µs, unstable at 625 µs"


# The coupled arm's sampled loop (knee_stability::coupled through the binding)

ARM_RIG = decode_rig(_native.parse_rig(_native.default_rig_toml()))


def _arm():
    from knee_ctl.arm.dynamics import ArmDynamics

    return ArmDynamics.from_rig(ARM_RIG)


@pytest.mark.parametrize(("ts2", "joint", "arm"), [(1e-3, 0.8847, 1.0301), (2e-3, 1.0552, 1.4357), (5e-3, 1.8386, 2.5924), (625e-6, 0.9256, 0.9346)])
def test_the_coupled_arm_at_zone_iii_gains_is_less_stable_than_its_joints(ts2, joint, arm):
    """θ2 = 90°, K_p 1350 N·m/rad and K_d 10.8 N·m·s/rad on both joints (zone III's 10000/80
    units), no delay, the reproductions' filter: per joint (joint 2's M22, the thesis's
    analysis) against the arm, whose lighter mode has eig(M)'s 0.0064 kg·m²."""
    from knee_ctl.control import coupled_stability as sc

    fc = min(150.0, 0.4 / ts2)
    m = sc.mass_matrices(_arm(), [math.pi / 2])[0]
    assert np.linalg.eigvalsh(m)[0] == pytest.approx(0.0064007, abs=1e-6)
    per_joint = max(float(_native.stability_map(float(m[j, j]), 0.0, np.array([ts2]), np.array([1350.0]), np.array([10.8]), 0.0, fc)[0, 0, 0]) for j in (0, 1))
    coupled = float(sc.joint_space_radii(_arm(), [math.pi / 2], (1350.0, 1350.0), (10.8, 10.8), ts2, 0.0, fc)[0])
    assert per_joint == pytest.approx(joint, abs=1e-4)
    assert coupled == pytest.approx(arm, abs=1e-4)


def test_one_coupled_axis_is_the_per_joint_map():
    from knee_ctl.control import coupled_stability as sc

    ts2, kp, kd = [625e-6, 2e-3], [200.0, 1350.0], [2.7, 10.8]
    per_joint = _native.stability_map(0.0132, 0.1, np.array(ts2), np.array(kp), np.array(kd), 1.0, 150.0)
    for a, t in enumerate(ts2):
        for b, p in enumerate(kp):
            for c, d in enumerate(kd):
                got = sc.radii(np.array([[[0.0132]]]), [0.1], np.array([[[p]]]), np.array([[[d]]]), t, 1.0, 150.0)[0]
                assert got == pytest.approx(per_joint[a, b, c], rel=2e-4)


@settings(max_examples=25, deadline=None)
@given(theta1=hs.floats(-math.pi, math.pi), theta2=hs.floats(0.3, 2.8), k=hs.floats(500.0, 2e4), b=hs.floats(5.0, 100.0), ts2=hs.sampled_from([625e-6, 1e-3, 2e-3]))
def test_isotropic_cartesian_gains_do_not_depend_on_the_base_angle(theta1, theta2, k, b, ts2):
    """Jᵀ (k I) J = k JᵀJ turns with θ1 only as a rotation of the hand's frame: the coupled
    radius depends on θ2 alone; and the gain matrix is symmetric."""
    from knee_ctl.control import coupled_stability as sc

    m = sc.mass_matrices(_arm(), [theta2])
    rho = []
    for t1 in (0.0, theta1):
        q = np.array([t1, theta2, 0.0])
        kp, kd = sc.cartesian_gains(ARM_RIG, q, k * np.eye(2)), sc.cartesian_gains(ARM_RIG, q, b * np.eye(2))
        assert np.allclose(kp, kp.T)
        rho.append(float(sc.radii(m, [0.0, 0.0], kp[None], kd[None], ts2, 1.0, 150.0)[0]))
    assert rho[1] == pytest.approx(rho[0], rel=2e-4)


def test_the_coupled_binding_names_a_bad_configuration():
    from knee_ctl.control import coupled_stability as sc

    good = sc.mass_matrices(_arm(), [1.0])[0]
    bad = np.array([[0.01, 0.02], [0.02, 0.01]])  # not positive definite
    gains = np.broadcast_to(np.diag([1350.0, 1350.0]), (2, 2, 2))
    with pytest.raises(_native.ConfigError, match=r"configuration 1: mass: must be positive definite"):
        sc.radii(np.array([good, bad]), [0.0, 0.0], gains, gains, 1e-3, 0.0, None)
    with pytest.raises(_native.ConfigError, match="kp, kd: shapes"):
        sc.radii(np.array([good]), [0.0, 0.0], gains, gains, 1e-3, 0.0, None)


def test_stability_reports_the_coupled_arms_worst_configuration(tmp_path, capsys):
    from knee_ctl.cli.main import main

    assert main(["stability", "--ts2-us", "625", "--kp", "1350", "--kd", "10.8", "--delay", "0", "--velocity-filter-hz", "150", "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().err  # the console writes to stderr
    assert "per joint (the thesis's analysis" in out and "ρ coupled, worst = 625 µs 1.237 at θ2 0°" in out
    c = json.loads((tmp_path / "a" / "stability.json").read_text())["coupled"]
    assert c["worst_theta2_deg"] == [[[0.0]]] and c["worst_spectral_radius"][0][0][0] == pytest.approx(1.2367, abs=1e-3)
    assert main(["stability", "--ts2-us", "625", "--kp", "1350", "--kd", "10.8", "--delay", "0", "--velocity-filter-hz", "150", "--theta2-deg", "90", "--out", str(tmp_path / "b")]) == 0
    assert "ρ coupled, worst = 625 µs 0.935 at θ2 90°" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["stability", "--theta2-deg", "200", "--out", str(tmp_path / "c")])
    assert "--theta2-deg: '200': give elbow angles from 0 to 180°" in capsys.readouterr().err.splitlines()[-1]


def test_over_seeds_takes_the_cases_that_differ_in_their_seed_together():
    from knee_ctl.tools.sweep import over_seeds

    def row(strategy, seed, peak, p99, speed, causes=("stop",)):
        return {
            "case": seed,
            "strategy.name": strategy,
            "seed": seed,
            "max_penetration_mm": peak,
            "p99_boundary_penetration_mm": p99,
            "boundary_speed_mm_s": speed,
            "boundary_hand_force_n": 10.0,
            "safe_state_causes": list(causes),
            "error": None,
        }

    rows = [row("a", 1, 0.1, 0.05, 2.0), row("a", 2, 0.3, 0.07, 4.0, ("force", "stop")), row("a", 3, 0.2, 0.06, 3.0), row("b", 1, 0.5, 0.4, 1.0)]
    rows.append({**row("b", 2, 9.0, 9.0, 9.0), "error": "RuntimeError: x"})  # a failed case counts in no group
    a, b = over_seeds(rows, ["strategy.name"])
    assert (a["strategy.name"], a["seeds"], a["peak_penetration_mm"], a["median_peak_penetration_mm"], a["p99_boundary_penetration_mm"]) == ("a", 3, 0.3, 0.2, 0.07)
    assert a["boundary_speed_mm_s"] == 3.0 and a["unplanned_safe_states"] == 1
    assert (b["seeds"], b["peak_penetration_mm"]) == (1, 0.5)


def test_the_summary_measures_the_slide_along_the_boundary(tmp_path):
    """Eq. 6.17's hand along the 20 mm circle: the sensor reads its 10 N along the boundary
    and its outward push of 10 N × RAND, 5 N on average (RAND uniform in (0, 1)); the cutter
    slides along the boundary, mostly tangentially."""
    from knee_ctl.config.scenario import load
    from knee_ctl.processes.lockstep import run_sim

    s = run_sim(load(), 4.0, tmp_path / "sim")
    print(f"\nalong the boundary {s['boundary_time_s']} s: {s['boundary_speed_mm_s']} mm/s, |F| {s['boundary_hand_force_n']} N, outward {s['boundary_hand_force_outward_n']} N")
    assert s["boundary_time_s"] > 2.0
    assert s["boundary_hand_force_outward_n"] == pytest.approx(5.0, abs=1.5)
    assert 10.0 <= s["boundary_hand_force_n"] <= 15.0  # |(10, 10·RAND)|: from 10 to 14.1 N
    assert s["boundary_speed_mm_s"] > 0.5
    assert 0.0 < s["p99_boundary_penetration_mm"] <= s["max_penetration_mm"]
