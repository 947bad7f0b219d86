"""The recorder: run.mcap written during a real run, read back with the mcap library, after a
clean end and after kill -KILL; the same channels live over the Foxglove WebSocket protocol."""

import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from knee_ctl import _native
from knee_ctl.processes.launcher import run
from knee_ctl.recording import channels as ch
from knee_ctl.recording.mcap_reader import read_recording
from knee_ctl.run_folder.export import export_csv
from knee_ctl.run_folder.read import RunFolder
from knee_ctl.run_folder.report import write_report
from knee_ctl.wire.messages import COL
from scenes import assert_the_boundary_swapped

pytestmark = pytest.mark.realtime

JSON_TOPICS = {
    ch.STATE_TOPIC: "knee_ctl.State",
    ch.CYCLE_TOPIC: "knee_ctl.HostCycleRecord",
    ch.COMMAND_TOPIC: "knee_ctl.Command",
    ch.HANDPIECE_TOPIC: "knee_ctl.Handpiece",
    ch.CAN_TOPIC: "knee_ctl.CanFrame",
}
PROTO_TOPICS = {ch.SCENE_TOPIC: "foxglove.SceneUpdate", ch.TF_TOPIC: "foxglove.FrameTransforms", ch.LOG_TOPIC: "foxglove.Log"}


@pytest.mark.slow
def test_a_run_records_every_tick_and_cycle_on_one_epoch_clock(tmp_path, default_resolved):
    summary = run(default_resolved, 2.0, tmp_path)
    wall_start_ns = summary["target_start_epoch_ns"]
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    factory = DecoderFactory()
    validators: dict[str, jsonschema.Draft202012Validator] = {}
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[factory])
        summ = reader.get_summary()
        assert summ is not None and summ.chunk_indexes, "a chunked, indexed file"
        assert len(summ.chunk_indexes) >= 4, "chunks closed as the run went"
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            first.setdefault(topic, message.log_time)
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                v = validators.setdefault(topic, jsonschema.Draft202012Validator(json.loads(schema.data)))
                v.validate(json.loads(message.data))
            else:
                assert (channel.message_encoding, schema.encoding) == ("protobuf", "protobuf")
                assert factory.decoder_for(channel.message_encoding, schema)(message.data) is not None
        names = {c.topic: summ.schemas[c.schema_id].name for c in summ.channels.values()}
    for topic, name in {**JSON_TOPICS, **PROTO_TOPICS}.items():
        assert names.get(topic) == name, f"{topic}: schema {names.get(topic)!r}"
    assert counts[ch.STATE_TOPIC] == summary["ticks"]
    assert counts[ch.CYCLE_TOPIC] == summary["host_cycles"]
    assert counts[ch.COMMAND_TOPIC] >= summary["commands_accepted"], "every command sent, with its gains"
    assert counts[ch.CAN_TOPIC] > 0 and counts[ch.CAN_SIGNALS_PREFIX + "HandleStatus"] > 0, "the handpiece's frames, decoded by the DBC"
    assert abs(min(first.values()) - wall_start_ns) < 1e9, "log times are epoch times from the run's start"
    assert summary["recorder"]["final"]
    # The folder's tables and CAN log are derived from the recording, at the run's counts.
    with np.load(tmp_path / "telemetry.npz") as z:
        ticks = z["data"][:, COL["tick"]].astype(int).tolist()
    with np.load(tmp_path / "host_cycles.npz") as z:
        host = z["data"]
    with can.LogReader(tmp_path / "can.asc") as logged:
        frames = list(logged)
    assert len(ticks) == summary["ticks"] and len(host) == summary["host_cycles"] and len(frames) == counts[ch.CAN_TOPIC]
    assert ticks == [m["tick"] for m in read_recording(tmp_path / "run.mcap", topics={ch.STATE_TOPIC}).topics[ch.STATE_TOPIC].messages]
    assert summary["derived"] == {"telemetry_rows": len(ticks), "host_cycles": len(host), "can_frames": len(frames), "recording_complete": True}
    assert not (tmp_path / "telemetry.partial").exists(), "the host writes no file while it cycles"
    offset_ms = (min(first.values()) - wall_start_ns) / 1e6
    print(f"run.mcap: {len(summ.chunk_indexes)} chunks; {counts[ch.STATE_TOPIC]} states, {counts[ch.CYCLE_TOPIC]} cycles; first log time {offset_ms:+.1f} ms from the target's start")


def _descendants(pid: int) -> list[int]:
    try:
        kids = [int(k) for k in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []
    return [k for c in kids for k in (c, *_descendants(c))]


@pytest.mark.slow
def test_kill_of_the_launcher_keeps_the_recording_up_to_its_last_chunk(tmp_path):
    out = tmp_path / "run"
    launched_ns = time.time_ns()
    launcher = subprocess.Popen([sys.executable, "-m", "knee_ctl.cli.main", "run", "--duration", "30", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    path = out / "run.mcap"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (path.exists() and path.stat().st_size > 400_000):
        time.sleep(0.2)
    children = _descendants(launcher.pid)
    killed_ns = time.time_ns()
    # Every process of the run at once, the launcher last: killed first, the reaper (or the
    # launcher) could still stop the recorder cleanly between two kills on a loaded machine.
    for pid in [*children, launcher.pid]:
        os.kill(pid, signal.SIGKILL)
    launcher.wait()
    time.sleep(0.5)
    _native.clean_stale_runs()
    rec = read_recording(path)  # every message up to the cut decoded (a message that does not raises)
    assert not rec.complete, "the file was cut off"
    assert not (out / "telemetry.npz").exists(), "nothing derived: the launcher was killed"
    for topic, name in {**JSON_TOPICS, **PROTO_TOPICS}.items():
        t = rec.topics[topic]
        assert t.schema_name == name and (t.schema_encoding, t.message_encoding) == (("jsonschema", "json") if topic in JSON_TOPICS else ("protobuf", "protobuf")), topic
    validator = jsonschema.Draft202012Validator(json.loads(rec.topics[ch.STATE_TOPIC].schema_data))
    for m in rec.topics[ch.STATE_TOPIC].messages[::97]:
        validator.validate(m)
    wall_start_ns = int(rec.metadata["knee_ctl"]["wall_start_ns"])
    assert launched_ns < wall_start_ns < killed_ns
    assert abs(min(t.log_times[0] for t in rec.topics.values() if t.log_times) - wall_start_ns) < 1e9, "log times are epoch times from the run's start"
    states = rec.topics[ch.STATE_TOPIC].messages
    ticks = [m["tick"] for m in states]
    steps = {b["tick"] - a["tick"] - (b["overruns"] - a["overruns"]) for a, b in itertools.pairwise(states)}
    assert len(ticks) > 1000 and ticks[0] == 0 and steps == {1}, "every tick up to the last chunk, no gap (but the deadlines the target skipped)"
    assert rec.count(ch.CYCLE_TOPIC) > len(ticks) / 8 - 20
    assert rec.count(ch.SCENE_TOPIC) > 0 and rec.count(ch.CAN_TOPIC) > 0
    assert rec.topics[ch.STATE_TOPIC].log_times[0] - rec.epoch_ns == round(ticks[0] * 625e3)
    # The folder's tools read the recording, and say the run is partial.
    folder = RunFolder.load(out)
    assert folder.partial and folder.recorded and len(folder.telemetry) == len(ticks)
    csv, _ = export_csv(out)
    assert len(csv.read_text().splitlines()) == len(ticks) + 1
    assert "Partial run" in write_report(out).read_text()
    print(f"killed: {len(ticks)} ticks recovered (0 to {ticks[-1]}), {rec.count(ch.CYCLE_TOPIC)} cycles; the reader stopped at: {rec.cut}")


@pytest.mark.slow
def test_foxglove_clients_receive_the_channels_live(tmp_path, default_resolved):
    from websockets.sync.client import connect

    urls: list[str] = []
    result: dict = {}
    t = threading.Thread(target=lambda: result.update(run(default_resolved, 6.0, tmp_path, foxglove_port=0, on_foxglove=urls.append)))
    t.start()
    try:
        deadline = time.monotonic() + 30
        while not urls and time.monotonic() < deadline:
            time.sleep(0.05)
        assert urls and urls[0].startswith("ws://127.0.0.1:")
        with connect(urls[0], subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            channels: dict[str, int] = {}
            while ch.CYCLE_TOPIC not in channels:
                msg = ws.recv(timeout=10)
                if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                    channels.update({c["topic"]: c["id"] for c in json.loads(msg)["channels"]})
            assert {ch.STATE_TOPIC, ch.SCENE_TOPIC, ch.TF_TOPIC} <= channels.keys()
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels[ch.CYCLE_TOPIC]}]}))
            got: list[dict] = []
            t0 = None  # the server is up before the target starts: count from the first message
            while t0 is None or time.monotonic() - t0 < 2.0:
                msg = ws.recv(timeout=10)
                if isinstance(msg, bytes) and msg[0] == 0x01:
                    sub, _log_time = struct.unpack_from("<IQ", msg, 1)
                    assert sub == 7
                    got.append(json.loads(msg[13:]))
                    t0 = t0 or time.monotonic()
            rate = len(got) / (time.monotonic() - t0)
    finally:
        t.join(60)
    rate_expected = 1.0 / default_resolved.rates.ts1_s
    assert rate_expected / 4 < rate < rate_expected * 2, f"{rate:.0f} messages/s on {ch.CYCLE_TOPIC}, expected about {rate_expected:.0f}"
    assert all(m["zone"] in (1, 2, 3) for m in got)
    print(f"foxglove: {len(got)} messages on {ch.CYCLE_TOPIC} in 2 s, {rate:.0f}/s (Ts1 rate {rate_expected:.0f}/s)")
    assert result.get("recorder", {}).get("final")


@pytest.mark.slow
def test_a_constraint_drawn_in_the_live_view_becomes_the_recorded_scenes_boundary(tmp_path, default_resolved):
    """A real run with the live view: a curve drawn over its API mid-run, swapped in by the
    host; the recorder (its own process, reading the drawing from the DPM) draws the new
    boundary in /scene from the swap on, and the scenario's before."""
    import math
    import urllib.request

    from knee_ctl.config.scenario import build_arm, build_constraint
    from knee_ctl.control.drawn import drawn_volume
    from knee_ctl.processes.launcher import new_prefix

    prefix = new_prefix()
    urls: list[str] = []
    result: dict = {}
    errors: list[BaseException] = []

    def go() -> None:
        try:
            result.update(run(default_resolved, 4.0, tmp_path, prefix=prefix, live_port=0, on_live=urls.append))
        except BaseException as e:  # noqa: BLE001 (reported below)
            errors.append(e)

    t = threading.Thread(target=go)
    t.start()
    answers = []
    try:
        deadline = time.monotonic() + 30
        while not urls and time.monotonic() < deadline:
            time.sleep(0.05)
        base, token = urls[0].split("/?token=")
        observer = _native.ReaderPort(prefix, "test-observer")
        arm, centre = build_arm(default_resolved), np.array(default_resolved.constraint["centre_m"])
        while len(answers) < 3 and (not answers or answers[-1][0] != 200):
            row = None
            while row is None or row[COL["time_s"]] < 0.2:
                observer.wait(0.1)
                row = observer.latest_state()
            # About the cutter, wide enough for zone II (10 mm), inside the monitor's margin.
            d = np.array(arm.forward(row[COL["q0"] : COL["q0"] + 3]))[:2] - centre
            cx, cy = centre + 0.3 * d
            radius_m = max(0.7 * float(np.hypot(*d)) + 4e-3, 0.014)
            body = {"points_m": [[cx + radius_m * math.cos(a), cy + radius_m * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)]}
            req = urllib.request.Request(base + "/api/constraint", data=json.dumps(body).encode(), headers={"Content-Type": "application/json", "X-Knee-Token": token}, method="POST")
            try:
                with urllib.request.urlopen(req, timeout=10) as r:
                    answers.append((r.status, json.loads(r.read())))
            except urllib.error.HTTPError as e:
                answers.append((e.code, json.loads(e.read())))
        del observer
    finally:
        t.join(60)
    assert not errors, errors
    assert answers[-1][0] == 200, answers
    assert result["live_constraints"] == 1
    drawn = json.loads((tmp_path / "live_constraints.json").read_text())
    t_swap_ns = round(drawn[0]["time_s"] * 1e9)
    old = build_constraint(default_resolved)
    new = drawn_volume(np.array(drawn[0]["points_m"]), old)
    rec = read_recording(tmp_path / "run.mcap")
    later_s = assert_the_boundary_swapped(rec, rec.epoch_ns, t_swap_ns, old, new)
    assert any("in force" in m.message for m in rec.topics[ch.LOG_TOPIC].messages)
    print(f"drawn constraint in force at t = {drawn[0]['time_s']:.3f} s; first scene with it {later_s * 1e3:.1f} ms later")


def test_a_taken_foxglove_port_refuses_the_run_before_anything_moves(tmp_path):
    """A recording that cannot start (here its Foxglove port is another program's) refuses the
    run in one line that says how to fix it; no target ever starts."""
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = tmp_path / "run"
        r = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "run", "--foxglove", "--port", str(port), "--duration", "1", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    line = [ln for ln in r.stderr.splitlines() if "knee-ctl run failed" in ln]
    assert line and f"127.0.0.1:{port}" in line[0] and "--port" in line[0] and "nothing was started" in line[0], r.stderr
    assert not (out / "telemetry.npz").exists() and not (out / "summary.json").exists()
