"""Lockstep: the whole system on simulated time — reproducible, and inside the constraint."""

import json

import numpy as np
from msgspec.structs import replace

from knee_ctl.processes.lockstep import run_sim, simulate
from knee_ctl.recording.mcap_reader import read_recording
from knee_ctl.run_folder.write import STAGE_DERIVE, STAGE_MEASURE, STAGE_WRITE


def _relative(m, epoch_ns: int):
    """A decoded message with its protobuf timestamps counted from the recording's anchor."""
    if isinstance(m, dict):
        return m
    if m.DESCRIPTOR.full_name == "google.protobuf.Timestamp":
        return m.seconds * 10**9 + m.nanos - epoch_ns
    out = {}
    for fd, v in m.ListFields():
        many = fd.is_repeated if hasattr(fd, "is_repeated") else fd.label == fd.LABEL_REPEATED
        if fd.message_type is None:
            out[fd.name] = list(v) if many else v
        else:
            out[fd.name] = [_relative(x, epoch_ns) for x in v] if many else _relative(v, epoch_ns)
    return out


def test_bit_identical_across_two_runs_with_one_seed(default_resolved):
    a, ha, _ = simulate(default_resolved, 1.0)
    b, hb, _ = simulate(default_resolved, 1.0)
    assert a.shape == b.shape and a.shape[0] > 1000
    assert np.array_equal(a, b, equal_nan=True)
    assert np.array_equal(ha, hb)
    other = replace(default_resolved, seed=default_resolved.seed + 1)
    c, _, _ = simulate(other, 1.0)
    assert not np.array_equal(a, c), "the seed must change the hand's noise"


def test_default_scenario_stays_inside(default_resolved, tmp_path):
    summary = run_sim(default_resolved, default_resolved.duration_s, tmp_path)
    assert summary["max_penetration_mm"] < 1.0
    assert summary["telemetry_gaps"] == 0
    assert summary["time_in_zone_s"]["zone1"] > 0, "the hand starts in zone I"
    assert summary["mean_free_zone_speed_mm_s"] > 1.0, "the hand moves the robot freely in zone I"
    assert [e["cause"] for e in summary["safe_state_entries"]] == ["stop"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["max_penetration_mm"] == summary["max_penetration_mm"]
    for f in ("telemetry.npz", "host_cycles.npz", "scenario.json", "xy.png"):
        assert (tmp_path / f).stat().st_size > 0


def test_the_hand_reaches_the_boundary_and_the_controller_pushes_back(default_resolved):
    tel, _host, interp = simulate(default_resolved, 3.0)
    from knee_ctl.wire.messages import COL

    xyz = interp.arm.forward_many(tel[:, COL["q0"] : COL["q0"] + 3])
    pen = interp.constraint.penetration_many(xyz)
    assert pen.max() > -0.5e-3, "the hand must push the cutter to the boundary"
    effort = tel[:, COL["effort0"] : COL["effort0"] + 3]
    assert np.abs(effort).max() > 0.3, "the law must resist in zone III"
    assert pen.max() < 1e-3


def test_deadman_release_and_press_again_resumes_after_a_rearm(default_resolved, tmp_path):
    from knee_ctl.wire.messages import COL, STATE

    r = replace(default_resolved, peripherals=replace(default_resolved.peripherals, deadman=((0.0, True), (2.0, False), (3.0, True))))
    tel, host, _ = simulate(r, 4.0, run_dir=tmp_path)
    t = tel[:, COL["time_s"]]
    safe = (tel[:, COL["flags"]].astype(int) & STATE["SAFE"]) != 0
    cutter = (tel[:, COL["flags"]].astype(int) & STATE["CUTTER_ON"]) != 0
    assert not safe[(t > 1.0) & (t < 2.0)].any()
    released = (t > 2.002) & (t < 3.0)
    assert safe[released].all() and not cutter[released].any()
    assert not safe[(t > 3.02) & (t < 3.9)].any(), "pressed again: the host re-armed"
    from knee_ctl.run_folder.write import HOST_COLUMNS

    assert host[:, HOST_COLUMNS.index("rearm")].sum() >= 2, "a re-arm at start and one after the press"


def test_deadman_release_reaches_the_safe_state_within_two_ticks_of_its_frame(default_resolved, tmp_path):
    """The handle's frame that says "released" reaches the handpiece's step at some time; the
    target, reading the handpiece service itself, is safe within two ticks of that time
    (whatever the host's command says). Times come from the CAN log, stamped on simulated time."""
    from knee_ctl.peripherals import frames
    from knee_ctl.peripherals.can_log import read_can_log
    from knee_ctl.wire.messages import COL, SAFE_CAUSES, STATE

    ts2 = default_resolved.rates.ts2_s
    release_s = 1.5 + 3 * ts2  # off the host period's grid: the frame waits for the next step
    r = replace(default_resolved, peripherals=replace(default_resolved.peripherals, deadman=((0.0, True), (release_s, False))))
    tel, _, _ = simulate(r, 2.0, run_dir=tmp_path)
    released = [m.timestamp for m in read_can_log(tmp_path / "can.asc") if (f := frames.decode(m)) is not None and f.name == frames.HANDLE_STATUS and not f.signals["deadman_pressed"]]
    assert released, "the log holds the handle's release"
    t_frame = released[0]
    ts1 = r.rates.ts1_s
    assert release_s <= t_frame < release_s + ts1 + 1e-9, f"the release frame at {t_frame} s, scripted at {release_s} s"
    t = tel[:, COL["time_s"]]
    safe = (tel[:, COL["flags"]].astype(int) & STATE["SAFE"]) != 0
    cause = tel[:, COL["safe_cause"]].astype(int)
    assert not safe[(t > 0.5) & (t < t_frame)].any(), "armed until the release"
    first = int(np.argmax(safe & (t >= t_frame)))
    assert SAFE_CAUSES[cause[first]] == "deadman"
    ticks = round((t[first] - t_frame) / ts2)
    print(f"\n[dead-man frame at {t_frame:.6f} s] safe at {t[first]:.6f} s: {ticks} tick(s) later")
    assert 0 <= ticks <= 2, f"safe {ticks} ticks after the frame reached the handpiece"


def test_the_plateau_example_keeps_the_cutter_inside(tmp_path):
    """The shipped tibial-plateau-like example (Fig. 7.14): a dozen points, B-spline densified."""
    from pathlib import Path

    from knee_ctl.config import scenario

    path = Path(__file__).parent.parent / "knee_ctl" / "scenarios" / "plateau.toml"
    r = scenario.load(path)
    assert len(r.constraint["points_m"]) == 12
    s = run_sim(r, 4.0, tmp_path)
    assert s["max_penetration_mm"] < 1.0
    assert s["time_in_zone_s"]["zone3"] > 0.5, "the hand takes the cutter to the boundary"


def test_two_sims_with_one_seed_write_the_same_files_but_for_the_wall_clock(default_resolved, tmp_path):
    """Every output of a lockstep run is a function of the scenario and the seed: the files of
    two runs differ only in summary.json's wall-clock fields, the CAN log's date header and
    the recording's anchor on the wall clock (its messages, and their log times counted from
    the anchor, are the same)."""
    stages: list[str] = []
    for name in ("a", "b"):
        run_sim(default_resolved, 1.0, tmp_path / name, stage=stages.append)
    assert stages == 2 * ["closing run.mcap", STAGE_MEASURE, STAGE_WRITE, STAGE_DERIVE], "the end of the run says what it is doing"
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert files == sorted(p.name for p in (tmp_path / "b").iterdir())
    assert {"can.asc", "run.mcap", "summary.json", "telemetry.npz", "host_cycles.npz", "xy.png"} <= set(files)
    wall_clock = {"wall_s", "real_time_factor", "command_wall_s", "command_real_time_factor"}
    for name in files:
        a, b = (tmp_path / "a" / name).read_bytes(), (tmp_path / "b" / name).read_bytes()
        if name == "summary.json":
            sa, sb = json.loads(a), json.loads(b)
            assert {k: v for k, v in sa.items() if k not in wall_clock} == {k: v for k, v in sb.items() if k not in wall_clock}
            for x in (sa, sb):  # the whole command holds the run and its recording
                assert x["command_wall_s"] >= x["wall_s"] > 0 and x["command_real_time_factor"] <= x["real_time_factor"]
        elif name == "run.mcap":
            ra, rb = (read_recording(tmp_path / n / name) for n in ("a", "b"))
            assert ra.complete and rb.complete and ra.topics.keys() == rb.topics.keys()
            for topic in ra.topics:
                ta, tb = ra.topics[topic], rb.topics[topic]
                ma, mb = ([_relative(m, r.epoch_ns) for m in t.messages] for t, r in ((ta, ra), (tb, rb)))
                assert ma == mb, f"run.mcap {topic}: the messages differ"
                assert [t - ra.epoch_ns for t in ta.log_times] == [t - rb.epoch_ns for t in tb.log_times], f"run.mcap {topic}: the log times differ"
            wall = {"epoch_ns_at_tick0", "wall_start_ns"}
            assert {k: v for k, v in ra.metadata["knee_ctl"].items() if k not in wall} == {k: v for k, v in rb.metadata["knee_ctl"].items() if k not in wall}
        elif name == "can.asc":
            la, lb = a.split(b"\n"), b.split(b"\n")
            assert la[0].startswith(b"date ") and la[1:] == lb[1:], "the CAN log differs beyond its date header"
            assert len(la) > 100, "the log holds the handpiece's frames"
        else:
            assert a == b, f"{name} differs between two runs with one seed"


def test_the_recording_does_not_depend_on_the_blocks_its_ticks_come_in(default_resolved, tmp_path):
    """knee-ctl sim hands the recording its ticks in blocks (its costs per call paid per
    block); the recorder process gets whatever the DPM delivered. Every topic's messages and
    log times are the same for blocks of one host period, of 0.1 s and of an odd 0.37 s."""
    from knee_ctl.recording.mcap_writer import Recording

    got = []
    for i, block_s in enumerate((default_resolved.rates.ts1_s, 0.1, 0.37)):
        rec = Recording(tmp_path / f"{i}.mcap", default_resolved, "sim")
        rec.anchor(0, 0)
        try:
            simulate(default_resolved, 1.3, recording=rec, record_every_s=block_s)
        finally:
            rec.close()
        back = read_recording(tmp_path / f"{i}.mcap")
        got.append({topic: ([_relative(m, 0) for m in t.messages], t.log_times) for topic, t in back.topics.items()})
    assert got[0].keys() == got[1].keys() == got[2].keys() and got[0]["/scene"][0]
    for topic in got[0]:
        assert got[0][topic] == got[1][topic] == got[2][topic], f"{topic} depends on the blocks"


def test_the_whole_commands_time_counts_from_its_process_start(tmp_path):
    """``knee-ctl sim``'s command_wall_s counts its process from the start (the interpreter and
    the imports before the run): more than the run's own wall_s, and no more than the process
    took as seen from outside."""
    import subprocess
    import sys
    import time

    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "knee_ctl", "sim", "--duration", "0.2", "--out", str(tmp_path / "run"), "-q"], capture_output=True, text=True, timeout=300)
    outside = time.perf_counter() - t0
    assert done.returncode == 0, done.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["wall_s"] < s["command_wall_s"] <= outside + 0.01  # /proc's start time is to 10 ms
    assert 0 < s["command_real_time_factor"] < s["real_time_factor"]


def test_the_rig_takes_its_world_in_one_payload_and_names_a_bad_part():
    import msgspec
    import pytest

    from knee_ctl import _native
    from knee_ctl.config.resolved import NativeWorld
    from knee_ctl.config.scenario import load, native_world

    r = load(None)
    world = json.loads(native_world(r))
    # The payload's one schema is NativeWorld's; the binding takes exactly its parts.
    assert set(world) == {f.name for f in msgspec.structs.fields(NativeWorld)}
    _native.Lockstep(json.dumps(world), 1)
    for bad, named in (({**world, "extra": 1}, "extra"), ({k: v for k, v in world.items() if k != "seed"}, "seed"), ({**world, "seed": "one"}, "seed"), ({**world, "target": {}}, "target")):
        with pytest.raises(_native.ConfigError, match=named):
            _native.Lockstep(json.dumps(bad), 1)
