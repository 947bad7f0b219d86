"""The handpiece process (``python -m knee_ctl.processes.handpiece``): the CAN bus and devices.

It owns the run's CAN bus through python-can (and, with emulated devices, the devices on it),
and publishes what they say on the ``handpiece`` service: at once when a frame changes it,
and every host period otherwise, so the target can tell a quiet service from a quiet hand.
The target acts on a released dead-man or a pressed e-stop itself; the host reads the same
sample. From the target's newest state it sends the host heartbeat (with the safe flag) and
the spindle command, and it writes the CAN log; every frame it logs it also publishes on the
``can`` service for the recorder. Nothing here shares a process with the
control cycle. It prints ``{"ready": ...}`` once the service is open, and a final
``{"handpiece": {...}}`` report. Exit codes: 0 done, 3 shared-memory failure, 6 the CAN bus
would not open.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import can

from knee_ctl import _native
from knee_ctl.config.resolved import PeripheralsConfig
from knee_ctl.peripherals import CanOpenError
from knee_ctl.peripherals.handpiece import Handpiece
from knee_ctl.processes import role
from knee_ctl.processes.stop import Stop
from knee_ctl.wire.messages import StateView, frame_flags

#: Longest wait for a frame between two turns, s: the emulated devices' own frames are due
#: on this grid, and the heartbeat and spindle follow the target's state this often.
TURN_S = 0.001
#: The run ends when the target's final state is seen, or after this long without any state.
TARGET_LOST_S = 5.0


def run_handpiece(peripherals: PeripheralsConfig, prefix: str, out: Path | None, period_s: float) -> dict[str, Any]:
    """Runs until the target's final state (or a signal); returns the counts for the report."""
    port = _native.HandpiecePort(prefix)

    frames = [0]  # published, for the recording's losses

    def publish_frame(msg: can.Message) -> None:  # for the recorder: the bus may allow one reader
        port.publish_can(msg.timestamp, msg.arbitration_id, frame_flags(msg), bytes(msg.data))
        frames[0] += 1

    hp = Handpiece(peripherals, out, on_frame=publish_frame)
    # The one writer of the handpiece service: the target and the host take samples from it alone.
    role.emit(ready=prefix, publishers={"handpiece": port.publisher_id})
    # The handpiece's clock is the target's: the newest state's time plus what has passed since
    # it came (0 until the first state). The devices' scripts and the CAN log count on it.
    mono_at_state = time.monotonic()
    state_time_s = 0.0
    state: StateView | None = None
    last_flags: int | None = None
    next_due = 0.0
    published = 0
    now = 0.0
    try:
        while not Stop.requested:
            row = port.latest_state()
            mono = time.monotonic()
            if row is not None:
                state = StateView(row)
                state_time_s, mono_at_state = state.time_s, mono
                if state.final:
                    break
            elif state is not None and mono - mono_at_state > TARGET_LOST_S:
                break
            now = max(now, state_time_s + (mono - mono_at_state) if state is not None else 0.0)
            ps = hp.step(now, state)
            reading = hp.reading(ps)
            flags = reading[0]
            if flags != last_flags or now >= next_due:
                port.publish(now, *reading)
                published += 1
                last_flags = flags
                next_due = now + period_s
            hp.wait_frame(TURN_S)
    finally:
        hp.close(now)
    m = hp.monitor
    return {"samples_published": published, "frames_published": frames[0], "frames_received": m.frames_received, "frames_unknown": m.frames_unknown, "frames_bad": m.frames_bad}


def main(argv: list[str] | None = None) -> int:
    ap = role.parser("knee_ctl.processes.handpiece", __doc__)
    ap.add_argument("--out", type=Path, default=None, help="run folder (the CAN log is written there)")
    args = ap.parse_args(argv)
    from knee_ctl.log import configure

    configure("knee-ctl handpiece")  # the level the command line chose, inherited
    resolved = role.start(args.config, "handpiece", sha256=args.config_sha256)
    return role.finish(lambda: run_handpiece(resolved.peripherals, args.prefix, args.out, resolved.rates.ts1_s), "handpiece", ((CanOpenError, "CAN", 6),))


if __name__ == "__main__":
    sys.exit(main())
