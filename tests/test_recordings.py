"""Recordings of a finished run: MCAP, CSV, plots, the HTML report and their commands.

Real files throughout: one short lockstep run writes a complete run folder, and every tool
works from that folder alone, as a user's would.
"""

import argparse
import html
import json
import shutil

import numpy as np
import pytest

from knee_ctl.cli.run_folder import add_commands
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.recording import json_schemas
from knee_ctl.recording.json_schemas import HOST_TOPIC, STATE_TOPIC, SUMMARY_TOPIC
from knee_ctl.run_folder import export_mcap
from knee_ctl.run_folder.export import export_csv
from knee_ctl.run_folder.export_mcap import read_mcap, write_mcap
from knee_ctl.run_folder.plots import PLOT_FILES, plot_run, plot_timing
from knee_ctl.run_folder.read import RunFolder
from knee_ctl.run_folder.report import write_report

try:
    import jsonschema
except ImportError:  # checked below by a small validator of the keywords the schemas use
    jsonschema = None


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, default_resolved):
    out = tmp_path_factory.mktemp("run")
    run_sim(default_resolved, 2.0, out)
    return out


@pytest.fixture
def copy_of_run(run_dir, tmp_path):
    """A private copy of the run folder as the run left it (without what other tests wrote
    into it), for tests that change or remove a file."""
    dst = tmp_path / "copy"
    ours = ["export.mcap", "*.csv", "report.html", *(f for f in PLOT_FILES if f != "xy.png")]
    shutil.copytree(run_dir, dst, ignore=shutil.ignore_patterns(*ours))
    return dst


def _schema_errors(value, schema, where="$"):
    """JSON Schema check of type, enum, properties, required, additionalProperties, items,
    minItems and maxItems: the keywords our schemas use."""
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        kinds = {
            "object": isinstance(value, dict),
            "array": isinstance(value, list),
            "string": isinstance(value, str),
            "boolean": isinstance(value, bool),
            "null": value is None,
            "integer": isinstance(value, int) and not isinstance(value, bool),
            "number": isinstance(value, (int, float)) and not isinstance(value, bool),
        }
        if not any(kinds[t] for t in types):
            return [f"{where}: {value!r} is not of type {types}"]
    errors = []
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{where}: {value!r} not in {schema['enum']}")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        errors += [f"{where}: missing {k!r}" for k in schema.get("required", []) if k not in value]
        extra = schema.get("additionalProperties", True)
        for k, v in value.items():
            if k in props:
                errors += _schema_errors(v, props[k], f"{where}.{k}")
            elif extra is False:
                errors.append(f"{where}: unexpected {k!r}")
            elif isinstance(extra, dict):
                errors += _schema_errors(v, extra, f"{where}.{k}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", len(value)):
            errors.append(f"{where}: {len(value)} items")
        for i, v in enumerate(value):
            errors += _schema_errors(v, schema.get("items", {}), f"{where}[{i}]")
    return errors


def _assert_valid(messages, schema):
    if jsonschema is not None:
        jsonschema.Draft202012Validator.check_schema(schema)
        validator = jsonschema.Draft202012Validator(schema)
        for m in messages:
            validator.validate(m)
    else:
        for m in messages:
            assert _schema_errors(m, schema) == []


def test_mcap_holds_every_tick_with_its_values_and_target_times(run_dir):
    path = write_mcap(run_dir)
    assert path == run_dir / "export.mcap"
    run = RunFolder.load(run_dir)
    log = read_mcap(path)
    assert set(log.messages) == {STATE_TOPIC, HOST_TOPIC, SUMMARY_TOPIC}
    assert all(enc == ("jsonschema", "json") for enc in log.encodings.values())

    states = log.messages[STATE_TOPIC]
    assert len(states) == len(run.telemetry) > 3000
    assert [m["tick"] for m in states] == run.col("tick").astype(int).tolist()
    assert np.array_equal([m["time_s"] for m in states], run.col("time_s"))
    assert np.array_equal([m["q"] for m in states], run.cols("q0", "q1", "q2"))
    assert np.array_equal([m["force_n"] for m in states], run.cols("force_n0", "force_n1", "force_n2"))
    assert [m["cmd_seq"] for m in states] == run.col("cmd_seq").astype(int).tolist()
    assert states[0]["safe_cause"] == "startup" and states[-1]["safe"] and states[-1]["final"]
    assert np.allclose([m["cutter_xyz_m"][:2] for m in states[:1]], [run.scenario.constraint["centre_m"]])

    times = np.array(log.log_times[STATE_TOPIC])
    assert np.all(np.diff(times) > 0)
    assert np.array_equal(times, run.col("tick").astype(np.int64) * 625_000), "log_time = tick × Ts2 in ns"

    hosts = log.messages[HOST_TOPIC]
    assert len(hosts) == len(run.host)
    assert [m["seq"] for m in hosts] == run.host_col("seq").astype(int).tolist()
    assert np.all(np.diff(log.log_times[HOST_TOPIC]) > 0)
    assert log.messages[SUMMARY_TOPIC] == [json.loads((run_dir / "summary.json").read_text())]
    assert log.attachments["scenario.json"] == (run_dir / "scenario.json").read_bytes()
    assert log.metadata["knee_ctl"]["mode"] == "sim"


def test_mcap_messages_follow_their_schemas_and_the_docstring_names_every_field(run_dir):
    log = read_mcap(write_mcap(run_dir))
    for topic, schema in json_schemas.SCHEMAS.items():
        assert log.schemas[topic] == schema
        _assert_valid(log.messages[topic], schema)
        for name, prop in schema["properties"].items():
            assert prop.get("description"), f"{topic}.{name} has no description"
            if topic != SUMMARY_TOPIC:
                assert name in export_mcap.__doc__, f"{topic}.{name} is not documented"
    broken = dict(log.messages[STATE_TOPIC][5], q=[None, 0.0, 0.0])
    assert _schema_errors(broken, json_schemas.STATE_SCHEMA), "a non-finite value (null) must fail the schema"


def test_mcap_without_scenario_leaves_out_the_cutter_position(copy_of_run):
    (copy_of_run / "scenario.json").unlink()
    log = read_mcap(write_mcap(copy_of_run))
    assert "cutter_xyz_m" not in log.messages[STATE_TOPIC][0]
    assert "scenario.json" not in log.attachments
    _assert_valid(log.messages[STATE_TOPIC][:200], json_schemas.STATE_SCHEMA)


def test_the_exports_states_are_the_recorders(copy_of_run):
    """One builder of ``knee_ctl.State``: a folder from before the recorder (its tables, no
    run.mcap) exported after the fact holds the messages the recorder wrote for the same ticks,
    field for field and in the same order."""
    from knee_ctl.recording import channels as ch
    from knee_ctl.recording.mcap_reader import read_recording

    recorded = read_recording(copy_of_run / "run.mcap", topics={ch.STATE_TOPIC}).topics[ch.STATE_TOPIC].messages
    (copy_of_run / "run.mcap").unlink()
    assert not RunFolder.load(copy_of_run).recorded
    exported = read_mcap(write_mcap(copy_of_run)).messages[STATE_TOPIC]
    assert len(exported) == len(recorded) > 3000
    assert [list(m.items()) for m in exported] == [list(m.items()) for m in recorded]


def test_a_run_folders_file_appears_whole_or_not_at_all(tmp_path):
    from knee_ctl.run_folder.write import write_atomically

    def fail(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        write_atomically(tmp_path / "report.html", fail)
    assert list(tmp_path.iterdir()) == []
    assert write_atomically(tmp_path / "report.html", lambda tmp: tmp.write_text("whole")) == tmp_path / "report.html"
    assert [p.name for p in tmp_path.iterdir()] == ["report.html"] and (tmp_path / "report.html").read_text() == "whole"


def test_csv_has_a_header_with_units_and_a_row_per_tick(run_dir):
    tel_csv, host_csv = export_csv(run_dir)
    run = RunFolder.load(run_dir)
    header = tel_csv.read_text(encoding="ascii").splitlines()[0].split(",")
    assert len(header) == len(run.columns)
    assert [h.split(" [")[0] for h in header] == run.columns
    for expected in ("tick", "time_s [s]", "q0 [rad]", "q2 [m]", "dq0 [rad/s]", "effort0 [N*m]", "effort2 [N]", "force_n1 [N]", "flags"):
        assert expected in header
    data = np.loadtxt(tel_csv, delimiter=",", skiprows=1)
    assert data.shape == run.telemetry.shape
    assert np.array_equal(data, run.telemetry), "values read back exactly"
    host = np.loadtxt(host_csv, delimiter=",", skiprows=1, ndmin=2)
    assert host_csv.read_text().splitlines()[0].startswith("state_tick,state_time_s [s],seq")
    assert np.array_equal(host, run.host)


def test_plot_run_writes_the_plots_and_keeps_the_runs_xy_plot(run_dir):
    xy_before = (run_dir / "xy.png").read_bytes()
    paths = plot_run(run_dir)
    assert [p.name for p in paths] == list(PLOT_FILES)
    for p in paths:
        assert p.parent == run_dir
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    assert (run_dir / "xy.png").read_bytes() == xy_before


def test_timing_plot_draws_measured_times(copy_of_run):
    """A sim run times nothing (it says so on the plot); a measured one gets histograms."""
    with np.load(copy_of_run / "telemetry.npz") as z:
        columns, data = z["columns"], z["data"].copy()
    rng = np.random.default_rng(1)
    for name in ("lateness_s", "compute_s"):
        data[:, list(columns).index(name)] = rng.exponential(20e-6, len(data))
    np.savez_compressed(copy_of_run / "telemetry.npz", columns=columns, data=data)
    path = plot_timing(RunFolder.load(copy_of_run), copy_of_run / "timing.png")
    assert path.stat().st_size > 10_000


def test_report_is_one_page_with_summary_plots_and_escaped_config(run_dir):
    page = write_report(run_dir).read_text(encoding="utf-8")
    summary = json.loads((run_dir / "summary.json").read_text())
    scenario = json.loads((run_dir / "scenario.json").read_text())
    assert page.startswith("<!DOCTYPE html>")
    assert f"<th>max_penetration_mm</th><td>{summary['max_penetration_mm']}</td>" in page
    assert page.count('src="data:image/png;base64,') == len(PLOT_FILES)
    assert "<details><summary>scenario.json" in page
    assert html.escape(json.dumps(scenario, indent=2, ensure_ascii=False)) in page
    assert 'src="http' not in page and "<script" not in page, "nothing to fetch, nothing to run"


def test_report_escapes_text_from_the_run_folder(copy_of_run):
    summary = json.loads((copy_of_run / "summary.json").read_text())
    summary["note"] = "<script>alert('x')</script> & <b>"
    (copy_of_run / "summary.json").write_text(json.dumps(summary))
    page = write_report(copy_of_run).read_text(encoding="utf-8")
    assert "<script" not in page and "<b>" not in page.split("<h2>Summary</h2>")[1].split("<h2>Plots</h2>")[0].replace("<br>", "")
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; &lt;b&gt;" in page


def _parser():
    ap = argparse.ArgumentParser(prog="knee-ctl")
    add_commands(ap.add_subparsers(dest="command"))
    return ap


@pytest.mark.parametrize("command", ["export", "plot", "report"])
def test_commands_refuse_a_folder_that_does_not_exist(command, tmp_path, capsys):
    missing = tmp_path / "no-such-run"
    args = _parser().parse_args([command, str(missing)])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(missing) in err and "no such folder" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("command", ["export", "plot", "report"])
def test_commands_refuse_a_folder_without_telemetry(command, copy_of_run, capsys):
    (copy_of_run / "telemetry.npz").unlink()
    args = _parser().parse_args([command, str(copy_of_run)])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(copy_of_run) in err and "telemetry.npz" in err
    assert not (copy_of_run / "export.mcap").exists() and not (copy_of_run / "report.html").exists()


def test_export_writes_both_by_default_and_one_when_asked(copy_of_run, capsys):
    ap = _parser()
    args = ap.parse_args(["export", str(copy_of_run), "--csv"])
    assert args.func(args) == 0
    assert not (copy_of_run / "export.mcap").exists() and (copy_of_run / "telemetry.csv").exists()
    args = ap.parse_args(["export", str(copy_of_run)])
    assert args.func(args) == 0
    out = capsys.readouterr().out.split()
    assert out[-3:] == [str(copy_of_run / f) for f in ("export.mcap", "telemetry.csv", "host_cycles.csv")]


def test_commands_have_help(capsys):
    for command in ("export", "plot", "report"):
        with pytest.raises(SystemExit) as e:
            _parser().parse_args([command, "--help"])
        assert e.value.code == 0
        assert "RUN" in capsys.readouterr().out


def test_the_tables_and_the_can_log_are_the_recordings(run_dir, default_resolved):
    """run.mcap is the truth: telemetry.npz, host_cycles.npz and can.asc hold exactly what it
    holds (read here with the mcap library itself), which is what the simulation stepped."""
    import can
    from mcap.reader import make_reader

    from knee_ctl.processes.lockstep import simulate
    from knee_ctl.recording import channels as ch
    from knee_ctl.wire.messages import COL, STATE_COLUMNS

    topics: dict[str, list[dict]] = {}
    with open(run_dir / "run.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[ch.STATE_TOPIC, ch.CYCLE_TOPIC, ch.CAN_TOPIC], log_time_order=False):
            topics.setdefault(channel.topic, []).append(json.loads(message.data))
    summary = json.loads((run_dir / "summary.json").read_text())
    with np.load(run_dir / "telemetry.npz") as z:
        assert list(z["columns"]) == STATE_COLUMNS
        tel = z["data"]
    with np.load(run_dir / "host_cycles.npz") as z:
        host = z["data"]
    states, cycles = topics[ch.STATE_TOPIC], topics[ch.CYCLE_TOPIC]
    assert len(tel) == len(states) == summary["ticks"] and len(host) == len(cycles) == summary["host_cycles"]
    assert tel[:, COL["tick"]].astype(int).tolist() == [m["tick"] for m in states]
    for stem, field in (("q", "q"), ("dq", "dq"), ("effort", "effort"), ("force_n", "force_n"), ("counts", "encoder_counts")):
        assert np.array_equal(tel[:, COL[f"{stem}0"] : COL[f"{stem}0"] + 3], [m[field] for m in states]), stem
    assert np.array_equal(tel[:, COL["wall_energy_j"]], [m["wall_energy_j"] for m in states])
    assert host[:, 2].astype(int).tolist() == [m["cmd_seq"] for m in cycles] and np.array_equal(host[:, 5], [m["distance_m"] for m in cycles])
    # ... and what the simulation itself stepped, to the bit (a second run: one seed, one result).
    sim_tel, sim_host, _ = simulate(default_resolved, 2.0)
    assert np.array_equal(tel, sim_tel) and np.array_equal(host, sim_host)

    frames = topics[ch.CAN_TOPIC]
    with can.LogReader(run_dir / "can.asc") as reader:
        logged = list(reader)
    assert len(logged) == len(frames) > 100
    t0 = frames[0]["time_s"]  # the log's times count from its first frame
    for m, f in zip(logged, frames, strict=True):
        assert (m.arbitration_id, m.is_extended_id, m.is_rx, bytes(m.data)) == (f["arbitration_id"], f["extended"], f["direction"] == "rx", bytes.fromhex(f["data_hex"]))
        assert abs(m.timestamp - (f["time_s"] - t0)) < 1e-6, "ASC keeps µs"
    assert not (run_dir / "telemetry.partial").exists()
