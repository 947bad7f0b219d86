"""Handpiece peripherals over CAN (thesis 2.4: let go and the system goes safe).

Real python-can buses, no mocks: the ``virtual`` interface with a channel of its own per test
(so tests never meet), and one test over ``udp_multicast`` kept on this machine. Time is
injected (t = k/200 s, the host's 5 ms cycle), so every result is exact and repeatable.
"""

from __future__ import annotations

import itertools
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import cantools
import pytest

from knee_ctl.peripherals import (
    CAUSES,
    CanLogWriter,
    CanSpecError,
    DeviceGroup,
    EmulatedEStop,
    EmulatedHandle,
    EmulatedSpindle,
    Peripherals,
    PeripheralState,
    frames,
    open_bus,
    parse_can_spec,
    read_can_log,
)
from knee_ctl.peripherals.devices import EmulatedDevice

HOST_HZ = 200  # Ts1 = 5 ms


def ticks(t0_s: float, t1_s: float) -> Iterator[float]:
    """Host cycle times in [t0, t1), each exactly k/200."""
    for k in range(round(t0_s * HOST_HZ), round(t1_s * HOST_HZ)):
        yield k / HOST_HZ


@pytest.fixture
def make_bus() -> Iterator[Callable[[], can.BusABC]]:
    """Bus objects on one fresh virtual channel (one per node), all shut down afterwards."""
    channel = f"knee-test-{uuid.uuid4().hex}"
    opened: list[can.BusABC] = []

    def make() -> can.BusABC:
        bus = open_bus(f"virtual:{channel}")
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.shutdown()


class Bench:
    """Host monitor plus emulated devices, each on its own bus object, stepped together."""

    def __init__(self, make_bus: Callable[[], can.BusABC], devices: list[Callable[[can.BusABC], EmulatedDevice]], **monitor_kwargs: object) -> None:
        self.host = Peripherals(make_bus(), **monitor_kwargs)  # type: ignore[arg-type]
        self.devices = [d(make_bus()) for d in devices]

    def cycle(self, t: float, safe_state: bool = False) -> PeripheralState:
        for d in self.devices:
            d.step(t)
        self.host.send_heartbeat(t, safe_state)
        return self.host.poll(t)

    def run(self, t0: float, t1: float) -> dict[float, PeripheralState]:
        return {t: self.cycle(t) for t in ticks(t0, t1)}


def handle(script: list[tuple[float, bool]]) -> Callable[[can.BusABC], EmulatedDevice]:
    return lambda bus: EmulatedHandle(bus, script)


def estop(script: list[tuple[float, bool]] | None = None) -> Callable[[can.BusABC], EmulatedDevice]:
    return lambda bus: EmulatedEStop(bus, script or [])


SAMPLES: dict[str, dict[str, float]] = {
    frames.ESTOP_STATUS: {"estop_pressed": 1, "counter": 15},
    frames.HOST_HEARTBEAT: {"safe_state": 1, "counter": 9},
    frames.HANDLE_STATUS: {"deadman_pressed": 1, "counter": 7},
    frames.SPINDLE_COMMAND: {"enable": 1, "speed_rpm": 30000},
    frames.SPINDLE_STATUS: {"running": 1, "fault": 1, "counter": 3, "speed_rpm": 12345, "current_a": 12.34},
}


def test_dbc_defines_the_five_frames_as_11_bit_with_20_ms_heartbeats():
    db = frames.database()
    assert {m.name for m in db.messages} == set(SAMPLES)
    for m in db.messages:
        assert not m.is_extended_frame and m.frame_id <= 0x7FF
    for name in (frames.ESTOP_STATUS, frames.HOST_HEARTBEAT, frames.HANDLE_STATUS, frames.SPINDLE_STATUS):
        assert frames.period_s(name) == pytest.approx(0.020)
    assert frames.signal_range(frames.SPINDLE_COMMAND, "speed_rpm") == (0.0, 30000.0)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_dbc_round_trips_every_frame(name):
    msg = frames.encode(name, SAMPLES[name])
    assert msg.arbitration_id == frames.frame_id(name) and not msg.is_extended_id
    decoded = frames.decode(msg)
    assert decoded is not None and decoded.name == name
    assert decoded.signals == pytest.approx(SAMPLES[name])
    zeros = frames.decode(frames.encode(name, dict.fromkeys(SAMPLES[name], 0)))
    assert zeros is not None and all(v == 0 for v in zeros.signals.values())


def test_frames_refuse_out_of_range_values_and_foreign_or_short_frames():
    with pytest.raises(cantools.database.EncodeError, match="speed_rpm"):
        frames.encode(frames.SPINDLE_COMMAND, {"enable": 1, "speed_rpm": 30001})
    assert frames.decode(can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False)) is None
    assert frames.decode(can.Message(arbitration_id=frames.frame_id(frames.HANDLE_STATUS), data=b"\x01", is_extended_id=True)) is None
    with pytest.raises(frames.FrameError, match="SpindleStatus"):
        frames.decode(can.Message(arbitration_id=frames.frame_id(frames.SPINDLE_STATUS), data=b"\x01", is_extended_id=False))


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("virtual:knee", ("virtual", "knee")),
        ("udp_multicast:239.74.163.2", ("udp_multicast", "239.74.163.2")),
        ("socketcan:can0", ("socketcan", "can0")),
    ],
)
def test_parse_can_spec_accepts_the_examples(spec, expected):
    assert parse_can_spec(spec) == expected


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("", "INTERFACE:CHANNEL"),
        ("virtual", "INTERFACE:CHANNEL"),
        ("virtual:", "INTERFACE:CHANNEL"),
        (":can0", "INTERFACE:CHANNEL"),
        ("can0", "INTERFACE:CHANNEL"),
        ("sockcan:can0", "unknown interface 'sockcan'"),
        ("udp_multicast:10.0.0.1", "IPv4 multicast group"),
        ("udp_multicast:ff15::1", "IPv6 is not supported"),
        ("udp_multicast:knee", "IPv4 multicast group"),
        ("socketcan:can 0", "not a network interface name"),
        ("socketcan:a_much_too_long_name", "not a network interface name"),
        ("virtual:my knee", "must not contain spaces"),
    ],
)
def test_parse_can_spec_refuses_bad_specs_naming_the_flag(spec, says):
    with pytest.raises(CanSpecError, match="--can") as info:
        parse_can_spec(spec)
    assert says in str(info.value)
    assert isinstance(info.value, ValueError)


def test_nothing_is_alive_before_its_first_frame(make_bus):
    bench = Bench(make_bus, [])
    s = bench.cycle(0.0)
    assert not (s.handle_alive or s.estop_alive or s.spindle_alive)
    assert not s.safe_to_move and not s.safe_to_cut
    assert s.cause == "estop_not_seen"


def test_deadman_release_is_seen_at_the_first_poll_and_pressing_again_restores(make_bus):
    bench = Bench(make_bus, [handle([(0.0, True), (2.0, False), (3.0, True)]), estop()])
    states = bench.run(0.0, 4.0)
    for t, s in states.items():
        assert s.handle_alive and s.estop_alive, t
        if 2.0 <= t < 3.0:
            assert not s.deadman_pressed and not s.safe_to_move and s.cause == "deadman_released", t
        else:
            assert s.deadman_pressed and s.safe_to_move and s.cause == "none", t
    assert {s.cause for s in states.values()} <= set(CAUSES)


def test_estop_press_is_seen_at_the_first_poll(make_bus):
    bench = Bench(make_bus, [handle([(0.0, True)]), estop([(1.0, True), (1.5, False)])])
    states = bench.run(0.0, 2.0)
    assert [t for t, s in states.items() if not s.safe_to_move] == list(ticks(1.0, 1.5))
    assert states[1.0].estop_pressed and states[1.0].cause == "estop"


@pytest.mark.parametrize(("which", "cause"), [(0, "handle_heartbeat_lost"), (1, "estop_heartbeat_lost")])
def test_a_device_that_stops_its_heartbeat_is_lost_after_the_timeout(make_bus, which, cause):
    bench = Bench(make_bus, [handle([(0.0, True)]), estop()], heartbeat_timeout_s=0.1)
    assert bench.run(0.0, 1.0)[0.995].safe_to_move
    dying = bench.devices[which]
    last_frame_s = 0.98  # the 20 ms heartbeats fall on 0.96, 0.98, ...; the one at 1.0 never goes
    dying.die()
    states = bench.run(1.0, 1.5)
    for t, s in states.items():
        alive = s.handle_alive if which == 0 else s.estop_alive
        expected = t <= last_frame_s + 0.1 + 1e-9
        assert alive == expected and s.safe_to_move == expected, t
        if not expected:
            assert s.cause == cause
    dying.revive()
    assert bench.cycle(1.5).safe_to_move


def test_a_counter_that_does_not_advance_is_not_a_heartbeat(make_bus):
    host = Peripherals(make_bus(), heartbeat_timeout_s=0.1)
    stuck = make_bus()
    for t in ticks(0.0, 0.5):
        if round(t * HOST_HZ) % 4 == 0:  # every 20 ms, the same frame replayed
            stuck.send(frames.encode(frames.HANDLE_STATUS, {"deadman_pressed": 1, "counter": 5}))
        s = host.poll(t)
        assert s.handle_alive == (t <= 0.1 + 1e-9), t
    assert host.handle.stale_frames > 0


def test_the_monitor_counts_foreign_and_malformed_frames_and_carries_on(make_bus):
    host = Peripherals(make_bus())
    other = make_bus()
    other.send(can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False))
    other.send(can.Message(arbitration_id=frames.frame_id(frames.SPINDLE_STATUS), data=b"\x01", is_extended_id=False))
    other.send(frames.encode(frames.ESTOP_STATUS, {"estop_pressed": 0, "counter": 0}))
    s = host.poll(0.0)
    assert (host.frames_unknown, host.frames_bad, host.frames_received) == (1, 1, 1)
    assert s.estop_alive and not s.spindle_alive


def test_device_scripts_are_checked():
    with pytest.raises(ValueError, match="non-decreasing"):
        EmulatedHandle(None, [(1.0, True), (0.5, False)])
    with pytest.raises(ValueError, match="True or False"):
        EmulatedEStop(None, [(0.0, 1)])


def test_spindle_obeys_enable_and_speed_and_its_current_rises_with_the_load(make_bus):
    bench = Bench(make_bus, [lambda bus: EmulatedSpindle(bus, idle_current_a=0.5, current_per_newton_a=0.05)])
    spindle = bench.devices[0]
    assert isinstance(spindle, EmulatedSpindle)
    s = bench.cycle(0.0)
    assert s.spindle_alive and not s.spindle_running and s.spindle_current_a == 0.0
    bench.host.command_spindle(True, 12000)
    s = bench.cycle(0.005)  # the spindle takes the command at its next step and reports the change at once
    assert s.spindle_running and s.spindle_speed_rpm == 12000 and s.spindle_current_a == pytest.approx(0.5)
    currents = []
    for i, load_n in enumerate([0.0, 10.0, 20.0, 40.0]):
        spindle.set_load_n(load_n)
        currents.append(list(bench.run(0.1 * (i + 1), 0.1 * (i + 2)).values())[-1].spindle_current_a)
    assert currents == pytest.approx([0.5, 1.0, 1.5, 2.5], abs=0.006)  # idle + k·F, 0.01 A resolution
    bench.host.command_spindle(True, 6000)
    s = bench.run(0.5, 0.53)[0.525]  # a speed change is periodic news: it shows with the next 20 ms status
    assert s.spindle_running and s.spindle_speed_rpm == 6000
    bench.host.command_spindle(False, 6000)
    s = bench.cycle(0.6)
    assert not s.spindle_running and s.spindle_speed_rpm == 0 and s.spindle_current_a == 0.0


def test_spindle_faults_above_its_rated_speed_until_disabled(make_bus):
    bench = Bench(make_bus, [handle([(0.0, True)]), estop(), lambda bus: EmulatedSpindle(bus, max_speed_rpm=20000)])
    bench.cycle(0.0)
    bench.host.command_spindle(True, 25000)
    s = bench.cycle(0.005)
    assert s.spindle_fault and not s.spindle_running and not s.safe_to_cut and s.safe_to_move
    bench.host.command_spindle(True, 15000)
    assert bench.cycle(0.010).spindle_fault  # latched
    bench.host.command_spindle(False, 0)
    bench.host.command_spindle(True, 15000)
    s = bench.cycle(0.015)
    assert not s.spindle_fault and s.spindle_running and s.safe_to_cut
    with pytest.raises(ValueError, match="speed_rpm"):
        bench.host.command_spindle(True, 30001)


def test_spindle_stops_when_the_host_heartbeat_stops_or_says_safe(make_bus):
    host = Peripherals(make_bus())
    spindle = EmulatedSpindle(make_bus(), host_timeout_s=0.1)
    spindle.step(0.0)
    assert not host.poll(0.0).spindle_running  # no host heartbeat heard yet
    host.command_spindle(True, 10000)
    for t in ticks(0.0, 0.5):
        host.send_heartbeat(t, safe_state=False)
        spindle.step(t)
        assert host.poll(t).spindle_running, t  # the heartbeat at 0 came before the spindle's first step
    last_heartbeat_s = 0.48
    for t in ticks(0.5, 0.8):  # the host falls silent
        spindle.step(t)
        assert host.poll(t).spindle_running == (t <= last_heartbeat_s + 0.1 + 1e-9), t
    for t in ticks(0.8, 0.9):  # the host is back, but a tripped cutter never restarts by itself
        host.send_heartbeat(t, safe_state=False)
        spindle.step(t)
        assert not host.poll(t).spindle_running, t

    def cycle(t: float, safe_state: bool) -> PeripheralState:
        host.send_heartbeat(t, safe_state)
        spindle.step(t)
        return host.poll(t)

    host.command_spindle(True, 10000)
    assert cycle(0.900, False).spindle_running
    assert not cycle(0.905, True).spindle_running  # safe_state is sent at once on the change, off-rhythm
    assert not cycle(0.910, False).spindle_running


def test_spindle_loss_forbids_cutting_but_not_moving(make_bus):
    bench = Bench(make_bus, [handle([(0.0, True)]), estop(), lambda bus: EmulatedSpindle(bus)])
    assert bench.run(0.0, 0.5)[0.495].safe_to_cut
    bench.devices[2].die()
    s = bench.run(0.5, 1.0)[0.995]
    assert not s.spindle_alive and not s.safe_to_cut and s.safe_to_move


def test_the_can_log_holds_every_frame_both_ways_in_bus_order_and_reads_back(make_bus, tmp_path):
    spy = make_bus()  # what the test sees, to compare with the log
    with CanLogWriter(make_bus(), tmp_path / "run") as recorder:
        bench = Bench(make_bus, [handle([(0.0, True), (0.1, False)]), estop(), lambda bus: EmulatedSpindle(bus)])
        bench.host.command_spindle(True, 8000)
        for t in ticks(0.0, 0.2):
            bench.cycle(t)
            recorder.poll()
    back = read_can_log(tmp_path / "run" / "can.asc")
    seen = []
    while (msg := spy.recv(timeout=0)) is not None:
        seen.append(msg)
    host_frames = 1 + 10  # the command and a heartbeat every 20 ms
    assert len(back) == len(seen) == recorder.frames == sum(d.frames_sent for d in bench.devices) + host_frames
    host_ids = {frames.frame_id(frames.SPINDLE_COMMAND), frames.frame_id(frames.HOST_HEARTBEAT)}
    for on_bus, read in zip(seen, back, strict=True):
        assert (read.arbitration_id, bytes(read.data)) == (on_bus.arbitration_id, bytes(on_bus.data))
        assert read.is_rx == (read.arbitration_id not in host_ids)
    assert sum(not m.is_rx for m in back) == host_frames
    assert all(b.timestamp >= a.timestamp for a, b in itertools.pairwise(back))
    assert back[-1].timestamp - back[0].timestamp == pytest.approx(seen[-1].timestamp - seen[0].timestamp, abs=1e-5)
    names = set()
    for m in back:
        decoded = frames.decode(m)
        assert decoded is not None
        names.add(decoded.name)
    assert names == set(SAMPLES)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for(what: str, poll: Callable[[], PeripheralState], ok: Callable[[PeripheralState], bool], timeout_s: float = 2.0) -> PeripheralState:
    """Real waiting for datagrams in flight, bounded; the logic still runs on injected time."""
    deadline = time.monotonic() + timeout_s
    while not ok(s := poll()):
        if time.monotonic() > deadline:
            raise AssertionError(f"udp_multicast: {what} not seen within {timeout_s} s; last state {s}")
        time.sleep(0.001)
    return s


def _igmp_devices(group: str) -> set[str] | None:
    """Network devices on which this machine is a member of ``group`` (None where /proc cannot say)."""
    path = Path("/proc/net/igmp")
    if not path.exists():
        return None
    wanted = socket.inet_aton(group)[::-1].hex().upper()  # the kernel prints it little-endian
    devices, device = set(), ""
    for line in path.read_text().splitlines()[1:]:
        if not line.startswith("\t"):
            device = line.split()[1]
        elif line.split()[0] == wanted:
            devices.add(device)
    return devices


def test_devices_and_monitor_over_udp_multicast_on_this_machine():
    """Two bus objects (devices, host) on the IPv4 group, joined on loopback only: nothing leaves the host."""
    spec = "udp_multicast:239.74.163.2"
    port = _free_udp_port()
    with open_bus(spec, port=port) as device_bus, open_bus(spec, port=port) as host_bus:
        hand = EmulatedHandle(device_bus, [(0.0, True), (0.1, False)])
        spindle = EmulatedSpindle(device_bus)
        group = DeviceGroup(device_bus, [hand, EmulatedEStop(device_bus), spindle])
        assert _igmp_devices("239.74.163.2") in ({"lo"}, None)  # joined on loopback, not on the LAN
        host = Peripherals(host_bus, heartbeat_timeout_s=0.1)
        host.send_heartbeat(0.0, safe_state=False)

        def at(t: float) -> Callable[[], PeripheralState]:
            def step() -> PeripheralState:
                group.step(t)
                return host.poll(t)

            return step

        s = _wait_for("all three devices", at(0.0), lambda s: s.handle_alive and s.estop_alive and s.spindle_alive)
        assert s.safe_to_move and s.deadman_pressed
        host.command_spindle(True, 9000)
        s = _wait_for("the spindle running", at(0.0), lambda s: s.spindle_running)
        assert s.spindle_speed_rpm == 9000
        s = _wait_for("the dead-man release", at(0.1), lambda s: not s.deadman_pressed)
        assert not s.safe_to_move and s.cause == "deadman_released"
        hand.die()
        s = _wait_for("the handle's heartbeat lost", at(0.25), lambda s: not s.handle_alive)
        assert s.cause == "handle_heartbeat_lost" and s.estop_alive
        assert host.frames_unknown == 0 and host.frames_bad == 0  # own echoes were dropped, not miscounted


def test_the_handpiece_process_does_not_import_the_recording():
    """The handpiece process owns the bus and publishes its frames; run.mcap, Foxglove and the
    run folder's tools are the recorder's, and none of them is loaded with it."""
    code = "import sys, knee_ctl.processes.handpiece; print(sorted(m for m in sys.modules if m.startswith(('knee_ctl.recording', 'knee_ctl.run_folder', 'mcap', 'foxglove'))))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert r.stdout.strip() == "[]"
