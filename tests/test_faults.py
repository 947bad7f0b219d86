"""Fault injection with real processes over real shared memory (issue: safety and faults).

Each test makes the fault happen for real and checks that the robot ends in the safe state;
the figures it measures are printed (run with -s to see them). Bounds are generous sanity
bounds: these VMs stall for up to ~100 ms, and timings belong in bench/.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from msgspec.structs import replace

from faults import Run, cutter_mm
from knee_ctl import _native
from knee_ctl.config import scenario
from knee_ctl.config.scenario import Resolved
from knee_ctl.peripherals import frames as can_frames
from knee_ctl.peripherals import read_can_log
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.run_folder.write import load_telemetry
from knee_ctl.wire.messages import COL, COMMAND_FIELDS, REJECTIONS, STATE

pytestmark = pytest.mark.realtime


def test_host_killed_target_goes_safe_within_its_watchdog(tmp_path):
    run = Run(tmp_path)
    try:
        run.wait_for(lambda s: not s.safe and s.time_s > 1.0, 15, "an armed robot")
        before = run.state()
        os.kill(run.host.pid, signal.SIGKILL)
        safe = run.wait_for(lambda s: s.safe, 5, "the safe state")
        assert safe.safe_cause == "watchdog"
        time.sleep(1.0)
        after = run.state()
        # The first safe tick, from the full-rate telemetry (the observer's own polling lags).
        tel = run.observer.drain()
        assert run.observer.blocks_lost == 0
        went_safe = tel[(tel[:, COL["tick"]] > before.tick) & ((tel[:, COL["flags"]].astype(np.int64) & STATE["SAFE"]) != 0)][0]
        ts2 = run.resolved.rates.ts2_s
        # Time from the last command the target accepted to the safe state, in target time.
        silence_s = (went_safe[COL["tick"]] - went_safe[COL["cmd_accepted_tick"]]) * ts2
        watchdog = run.resolved.interpreter.watchdog_s
        # The watchdog runs on tick time, which jumps over deadlines a stall made the loop skip:
        # it fires on the first tick past its timeout, one tick late at most (plus skipped ones).
        skipped = int(went_safe[COL["overruns"]] - before.row[COL["overruns"]])
        assert watchdog - 1e-9 <= silence_s <= watchdog + (skipped + 1) * ts2 + 1e-9, (silence_s, skipped)
        moved = float(np.linalg.norm(cutter_mm(run.resolved, after) - cutter_mm(run.resolved, safe)))
        moved_from_kill = float(np.linalg.norm(cutter_mm(run.resolved, after) - cutter_mm(run.resolved, before)))
        print(
            f"\n[host SIGKILL] safe {silence_s * 1e3:.1f} ms after the last command (watchdog {watchdog * 1e3:.0f} ms); "
            f"cutter moved {moved:.3f} mm in the 1 s after, {moved_from_kill:.3f} mm since the kill"
        )
        assert moved < 0.5, "the brake must hold the cutter against the hand"
        assert after.safe and after.flags & STATE["BRAKE_ON"] and not after.flags & STATE["CUTTER_ON"]
    finally:
        run.stop()


@pytest.mark.slow
def test_host_stalled_300ms_goes_safe_then_resumes_after_rearm(tmp_path):
    run = Run(tmp_path)
    try:
        run.wait_for(lambda s: not s.safe and s.time_s > 1.0, 15, "an armed robot")
        entries = int(run.state().row[COL["safe_entries"]])
        os.kill(run.host.pid, signal.SIGSTOP)
        time.sleep(0.3)
        safe = run.wait_for(lambda s: s.safe, 5, "the safe state")
        os.kill(run.host.pid, signal.SIGCONT)
        assert safe.safe_cause == "watchdog"
        resumed = run.wait_for(lambda s: not s.safe, 5, "the re-armed robot")
        assert int(resumed.row[COL["safe_entries"]]) == entries + 1
        assert resumed.row[COL["cmd_seq"]] > safe.row[COL["cmd_seq"]], "resumed on a new (re-arm) command"
        print(f"\n[host SIGSTOP 300 ms] safe at t={safe.time_s:.3f} s, re-armed by t={resumed.time_s:.3f} s")
    finally:
        run.stop()


def _invalid_commands(n_each: int) -> list[tuple[str, np.ndarray]]:
    """Commands the target must refuse, each kind of fault `n_each` times, numbered from 2."""
    good = np.zeros(len(COMMAND_FIELDS))
    good[COMMAND_FIELDS.index("layout_version")] = _native.LAYOUT_VERSION
    good[COMMAND_FIELDS.index("watchdog_s")] = 0.03
    good[COMMAND_FIELDS.index("flags")] = _native.COMMAND_FLAGS["SERVO_ENABLE"] | _native.COMMAND_FLAGS["DEADMAN"]
    out = []
    seq = 1  # after the writer's first, valid command: each takes the next number, as a host's would
    for kind in ("nan", "huge", "old", "layout", "flags"):
        for _ in range(n_each):
            v = good.copy()
            seq += kind != "old"
            v[COMMAND_FIELDS.index("seq")] = seq
            if kind == "nan":
                v[COMMAND_FIELDS.index("q_d0")] = np.nan
            elif kind == "huge":
                v[COMMAND_FIELDS.index("kp00")] = 1e9
            elif kind == "old":
                v[COMMAND_FIELDS.index("seq")] = 1  # not after the last accepted one
            elif kind == "layout":
                v[COMMAND_FIELDS.index("layout_version")] = 99
            elif kind == "flags":
                v[COMMAND_FIELDS.index("flags")] = 1 << 30
            out.append((kind, v))
    return out


def test_every_command_of_the_runs_writer_is_validated_and_a_flood_is_counted(tmp_path):
    """The run's own command writer (here the test) sends invalid commands: each is refused and
    counted. A flood faster than the ticks read it overflows the queue: what was lost unseen
    is counted from the gaps in seq."""
    run = Run(tmp_path, own_host=True)
    try:
        start = run.state()
        rejected0, accepted0 = int(start.row[COL["commands_rejected"]]), int(start.row[COL["commands_accepted"]])
        valid = np.zeros(len(COMMAND_FIELDS))
        valid[COMMAND_FIELDS.index("layout_version")] = _native.LAYOUT_VERSION
        valid[COMMAND_FIELDS.index("watchdog_s")] = 0.03
        valid[COMMAND_FIELDS.index("seq")] = 1
        run.writer.publish(valid)
        time.sleep(0.05)
        sent = 0
        for _, v in _invalid_commands(5):
            run.writer.publish(v)
            sent += 1
            time.sleep(0.002)
        time.sleep(0.2)
        mid = run.state()
        rejected = int(mid.row[COL["commands_rejected"]]) - rejected0
        print(f"\n[writer] sent {sent} invalid commands, the target refused {rejected}")
        assert rejected == sent
        assert int(mid.row[COL["commands_accepted"]]) == accepted0 + 1, "the valid one was applied"
        assert mid.row[COL["cmd_seq"]] == 1, "no invalid command was applied"
        # A flood: 5000 valid commands in a burst, far faster than one per tick.
        flood = 5000
        first = int(max(v[COMMAND_FIELDS.index("seq")] for _, v in _invalid_commands(5))) + 1
        for seq in range(first, first + flood):
            valid[COMMAND_FIELDS.index("seq")] = seq
            run.writer.publish(valid)
        time.sleep(0.3)
        end = run.state()
        seen = int(end.row[COL["commands_accepted"]]) + int(end.row[COL["commands_rejected"]]) - int(mid.row[COL["commands_accepted"]]) - int(mid.row[COL["commands_rejected"]])
    finally:
        report = run.stop()
    lost = report["intake"]["commands_lost"]
    print(f"[flood] {flood} sent: {seen} reached a tick, {lost} lost in the queue and counted")
    assert seen + lost == flood, "every command is either validated or counted as lost"
    assert end.row[COL["cmd_seq"]] == first + flood - 1


@pytest.mark.slow
def test_no_process_but_the_runs_own_writes_a_service_and_a_stale_one_is_refused(tmp_path):
    """A second writer on command or handpiece is refused by iceoryx2 while the run's own lives;
    a writer that takes a free slot (hand without a live view; command after the host died,
    with the issue's seq far ahead of the host's and a re-arm) is refused by the target's
    gates and counted, and never drives the robot."""
    run = Run(tmp_path)
    try:
        run.wait_for(lambda s: not s.safe and s.time_s > 0.5, 15, "an armed robot")
        for port, args in ((_native.CommandPort, ("forger",)), (_native.HandpiecePort, ("forger",))):
            with pytest.raises(_native.DpmError, match="one publisher"):
                port(run.prefix, *args)
        hand = _native.HandPort(run.prefix, "forger")  # no live view: the slot is free, the target takes none
        for _ in range(20):
            hand.publish([0.2, 0.2, 0.0], True)
            time.sleep(0.003)
        host_seq = int(run.state().row[COL["cmd_seq"]])
        os.kill(run.host.pid, signal.SIGKILL)
        safe = run.wait_for(lambda s: s.safe, 5, "the safe state")
        rejected0 = int(safe.row[COL["commands_rejected"]])
        forger = _native.CommandPort(run.prefix, "forger")  # the dead host's slot
        arm = np.zeros(len(COMMAND_FIELDS))
        arm[COMMAND_FIELDS.index("layout_version")] = _native.LAYOUT_VERSION
        arm[COMMAND_FIELDS.index("watchdog_s")] = 0.03
        arm[COMMAND_FIELDS.index("flags")] = _native.COMMAND_FLAGS["SERVO_ENABLE"] | _native.COMMAND_FLAGS["DEADMAN"] | _native.COMMAND_FLAGS["REARM"]
        forged = 50
        for i in range(forged):
            arm[COMMAND_FIELDS.index("seq")] = host_seq + 10**7 + i
            forger.publish(arm)
            time.sleep(0.004)
        time.sleep(0.2)
        end = run.state()
        del forger, hand
    finally:
        report = run.stop()
    print(f"\n[forged] {forged} commands from a stale writer: {end.row[COL['commands_rejected']] - rejected0:.0f} refused; the target's gates: {report['intake']}")
    assert end.safe and end.safe_cause == "watchdog", "the forger never re-armed the robot"
    assert int(end.row[COL["cmd_seq"]]) == host_seq or int(end.row[COL["cmd_seq"]]) < host_seq + 10**7
    assert int(end.row[COL["commands_rejected"]]) - rejected0 == forged
    assert REJECTIONS[int(end.row[COL["last_rejection"]])] == "foreign_publisher"
    assert report["intake"]["foreign_commands"] == forged
    assert report["intake"]["foreign_hands"] == 20


def _with(resolved: Resolved, **changes) -> Resolved:
    r = resolved
    for path, value in changes.items():
        section, key = path.split("__")
        r = replace(r, **{section: replace(getattr(r, section), **{key: value})})
    return r


def _run_cli(tmp_path, resolved: Resolved, duration: float):
    """knee-ctl run on a resolved scenario (written as the run folder's config)."""
    from knee_ctl.processes.launcher import RunError, run

    try:
        return run(resolved, duration, tmp_path / "run"), None
    except RunError as e:
        return None, e


@pytest.mark.slow
def test_deadman_release_at_2s_goes_safe_cuts_the_cutter_and_is_logged(tmp_path):
    r = _with(scenario.load(), peripherals__deadman=[[0.0, True], [2.0, False]])
    summary, err = _run_cli(tmp_path, r, 3.0)
    assert err is None, err
    entries = [e for e in summary["safe_state_entries"] if e["cause"] == "deadman"]
    assert len(entries) == 1, summary["safe_state_entries"]
    latency_ms = (entries[0]["time_s"] - 2.0) * 1e3
    _columns, tel = load_telemetry(tmp_path / "run")
    after = tel[tel[:, COL["time_s"]] >= entries[0]["time_s"]]
    flags = after[:, COL["flags"]].astype(np.int64)
    assert np.all(flags & STATE["SAFE"]) and not np.any(flags & STATE["CUTTER_ON"])
    frames = read_can_log(tmp_path / "run" / "can.asc")
    handle = [m for m in frames if m.arbitration_id == can_frames.frame_id(can_frames.HANDLE_STATUS)]
    assert handle and handle[0].data[0] & 1 and not handle[-1].data[0] & 1, "the CAN log shows the release"
    print(f"\n[dead-man released at 2.000 s] safe state at {entries[0]['time_s']:.4f} s: {latency_ms:.1f} ms (host period {r.rates.ts1_s * 1e3:.0f} ms); {len(frames)} CAN frames logged")
    # How soon, in real time, depends on when the host gets the CPU (these VMs stall); the
    # bound is pinned in simulated time by test_lockstep's dead-man test and measured here only.
    assert latency_ms >= 0.0


@pytest.mark.slow
def test_a_40N_push_trips_the_force_limit(tmp_path):
    r = _with(scenario.load(), hand__force_n=40.0)
    summary, err = _run_cli(tmp_path, r, 2.0)
    assert err is None, err
    causes = [e["cause"] for e in summary["safe_state_entries"]]
    assert causes[0] == "force", causes
    print(f"\n[40 N push] force trip at {summary['safe_state_entries'][0]['time_s']:.3f} s")


@pytest.mark.slow
def test_the_next_run_starts_cleanly_after_a_killed_target(tmp_path):
    run = Run(tmp_path)
    run.wait_for(lambda s: s.time_s > 0.5, 15, "a running target")
    os.kill(run.target.pid, signal.SIGKILL)
    t0 = time.monotonic()
    code = run.host.wait(30)
    print(f"\n[target SIGKILL] host exited with code {code} after {time.monotonic() - t0:.2f} s")
    assert code == 4
    run.target.wait(10)
    # The handpiece ends by itself once the target has been silent a while.
    for p in run.procs:
        p.wait(15)
    # Leave the crashed run's shared memory behind, as a crash would.
    for p in run.procs:
        for f in (p.stdout, p.stderr):
            f.close()
    del run.observer
    assert _native.run_files(run.prefix), "the crash left files"
    summary, err = _run_cli(tmp_path / "next", scenario.load(), 1.0)
    assert err is None, err
    assert summary["telemetry_gaps"] == 0
    assert run.prefix in summary["stale_runs_cleaned"]
    assert _native.run_files(run.prefix) == [], "the next start cleaned them"


@pytest.mark.slow
def test_a_killed_handpiece_process_puts_the_target_in_the_safe_state_by_itself(tmp_path):
    """The target reads the handpiece service every tick: when the handpiece process dies,
    the service goes quiet and the target goes safe within its timeout, whatever the host's
    commands still say (the host goes on commanding)."""
    run = Run(tmp_path)
    try:
        run.wait_for(lambda s: not s.safe and s.time_s > 1.0, 15, "an armed robot")
        os.kill(run.handpiece.pid, signal.SIGKILL)
        killed = run.state()
        safe = run.wait_for(lambda s: s.safe, 5, "the safe state")
        assert safe.safe_cause == "handpiece", safe.safe_cause
        timeout_s = run.resolved.peripherals.service_timeout_s
        print(f"\n[handpiece SIGKILL] safe {(safe.time_s - killed.time_s) * 1e3:.0f} ms later (service timeout {timeout_s * 1e3:.0f} ms)")
        # A forger on the freed handpiece slot claims the dead-man held and everything alive.
        forger = _native.HandpiecePort(run.prefix, "forger")
        f = _native.HANDPIECE_FLAGS
        held = f["DEADMAN_HELD"] | f["HANDLE_ALIVE"] | f["ESTOP_ALIVE"] | f["SPINDLE_ALIVE"]
        forged = 0
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            forger.publish(run.state().time_s, held, 0.0, 0.0, 0)
            forged += 1
            time.sleep(0.005)
        later = run.wait_for(lambda s: s.time_s > safe.time_s + 0.5, 5, "half a second more")
        assert later.safe and later.safe_cause == "handpiece", "no re-arm without the run's own handpiece"
        assert run.host.poll() is None, "the host keeps running; the target holds the robot safe"
        del forger
    finally:
        report = run.stop()
    print(f"[forged handpiece] {forged} samples sent, {report['intake']['foreign_handpiece']} refused by the target's gate")
    assert report["intake"]["foreign_handpiece"] == forged


@pytest.mark.slow
def test_a_killed_run_leaves_readable_telemetry(tmp_path):
    """Every process of the run killed at once: the recorder's run.mcap keeps the ticks up to
    its last whole chunk (the host writes no file while it cycles)."""
    run = Run(tmp_path, recorder=True)
    try:
        run.wait_for(lambda s: s.time_s > 1.5, 15, "1.5 s of run")
        for p in (run.recorder, run.host, run.target):
            os.kill(p.pid, signal.SIGKILL)
        for p in (run.recorder, run.host, run.target):
            p.wait(10)
    finally:
        run.stop()
    assert not (run.out / "telemetry.npz").exists() and not (run.out / "telemetry.partial").exists()
    columns, tel = load_telemetry(run.out)
    assert columns == list(_native.STATE_COLUMNS)
    assert len(tel) > 1000, "at least a second of ticks up to the kill"
    ticks = tel[:, COL["tick"]]
    assert np.all(np.diff(ticks) > 0)
    print(f"\n[run killed at ~1.5 s] {len(tel)} ticks readable, up to t={tel[-1, COL['time_s']]:.3f} s")


def test_lockstep_force_and_position_trips(tmp_path):
    """The same trips on simulated time: a 40 N hand, and a position monitor region tighter
    than where the hand takes the cutter."""
    r = _with(scenario.load(), hand__force_n=40.0)
    s = run_sim(r, 1.5, tmp_path / "force")
    assert s["safe_state_entries"][0]["cause"] == "force"
    r = scenario.load()
    monitor = replace(r.target.monitor, region=replace(r.target.monitor.region, radius_m=0.015))
    r = replace(r, target=replace(r.target, monitor=monitor))
    s = run_sim(r, 1.5, tmp_path / "position")
    assert s["safe_state_entries"][0]["cause"] == "position"


@pytest.mark.slow
def test_a_dead_device_heartbeat_goes_safe(tmp_path):
    """The handpiece devices in their own process on a cross-process bus; SIGKILL them and the
    lost heartbeats take the robot to the safe state."""
    r = scenario.load()
    # A stall of the handpiece process past the service's timeout latches the robot until the
    # dead-man is pressed again (docs/safety.md), which this test's devices never do: give the
    # service room for the VM's stalls, so that what the test sees is the devices' heartbeat.
    r = replace(r, peripherals=replace(r.peripherals, can="udp_multicast:239.74.163.2", devices="external", service_timeout_s=0.3))
    devices = subprocess.Popen([sys.executable, "-m", "knee_ctl.cli.main", "devices", "--can", r.peripherals.can, "--duration", "60"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    run = Run(tmp_path, resolved=r)
    try:
        run.wait_for(lambda s: not s.safe and s.time_s > 1.0, 20, "an armed robot (the devices heard)")
        os.kill(devices.pid, signal.SIGKILL)
        killed = run.state()
        safe = run.wait_for(lambda s: s.safe, 5, "the safe state")
        assert safe.safe_cause == "heartbeat", safe.safe_cause
        print(f"\n[devices SIGKILL] safe {(safe.time_s - killed.time_s) * 1e3:.0f} ms later (heartbeat timeout {r.peripherals.heartbeat_timeout_s * 1e3:.0f} ms)")
    finally:
        devices.wait(10)
        devices.stderr.close()
        run.stop()


def fault_rig_toml(kind: str, at_s: float) -> str:
    """The shipped 3-DOF rig file as a fault-injection rig with one fault of `kind` at `at_s`."""
    text = _native.default_rig_toml().replace('driver = "simulated-arm"', 'driver = "fault-injection"')
    joint = "joint = 1\n" if kind in ("encoder", "amplifier") else ""
    return f'{text}\n[fault_injection]\ninner_driver = "simulated-arm"\n[[fault_injection.fault]]\nkind = "{kind}"\nat_s = {at_s}\n{joint}'


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "cause"), [("encoder", "encoder"), ("amplifier", "amplifier"), ("communication", "rig_communication"), ("late-read", "rig_late")])
def test_a_rig_fault_takes_the_target_process_to_the_safe_state_in_its_tick(tmp_path, kind, cause):
    """The fault-injection rig (a rig outside the simulator, chosen by name in the rig file)
    in the real target process: the fault is the safe state in the tick it comes, with its
    cause, latched (the host does not re-arm a rig fault)."""
    at_s = 1.0
    resolved = replace(scenario.load(), rig_toml=fault_rig_toml(kind, at_s))
    run = Run(tmp_path, duration_s=4.0, resolved=resolved)
    try:
        run.wait_for(lambda s: not s.safe, 15, "an armed robot")
        safe = run.wait_for(lambda s: s.safe and s.time_s >= at_s - 0.01, 15, "the safe state after the fault")
        assert safe.safe_cause == cause
        time.sleep(0.3)
        assert run.state().safe, "latched"
        tel = run.observer.drain()
        went_safe = tel[(tel[:, COL["time_s"]] >= at_s - 1e-9) & ((tel[:, COL["flags"]].astype(np.int64) & STATE["SAFE"]) != 0)]
    finally:
        report = run.stop()
    first = report["rig_faults"]["first"]
    assert first is not None and first["cause"] == cause, first
    # The fault comes at the first rig read or write at or after at_s of rig time, and the
    # telemetry's first safe tick after it is that tick.
    assert len(went_safe) and int(went_safe[0][COL["tick"]]) == first["tick"], (went_safe[:1, COL["tick"]], first)
    print(f"\n[{kind}] safe with cause {cause} at tick {first['tick']} ({first['fault']}), the fault's own tick")
