"""The live view process (``python -m knee_ctl.processes.live``): the thesis's screen
(Fig. 7.34) in a browser, as its own process on the DPM.

It is a reader of the run: it reads the target's state and the host's cycles
(knee_ctl.live.pump), publishes the mouse's spring hand straight to the simulated rig's
``hand`` service, and sends drawn constraints to the host over the ``constraint`` service,
which the host checks again and swaps in between two cycles. Its web server (127.0.0.1 only,
token-guarded actions) shares no process with the control cycle, so no page, however many,
can take time from the host. The token comes in ``$KNEE_LIVE_TOKEN`` (never on the command
line, which every user can read). It prints ``{"live": URL}`` once serving and ends when the
target's final state arrives or on SIGINT/SIGTERM. Exit codes: 0 done, 3 shared-memory
failure, 7 the live view could not start (its port, its token).
"""

from __future__ import annotations

import os
import sys

from knee_ctl import _native
from knee_ctl.config.scenario import Resolved
from knee_ctl.control.build import build_interpreter
from knee_ctl.live.feed import LiveFeed
from knee_ctl.live.pump import DpmPump
from knee_ctl.live.server import LiveServer
from knee_ctl.processes import role
from knee_ctl.processes.stop import Stop

#: The longest wait for the target's wake-up in one turn, s.
TURN_S = 0.05
#: The live view's niceness: it gives way to every other process of the run.
LIVE_NICE = 10


class LiveViewError(RuntimeError):
    """The live view could not start (its port taken, no token)."""


def run_live(resolved: Resolved, prefix: str, port: int, token: str) -> None:
    if not token:
        raise LiveViewError(
            "KNEE_LIVE_TOKEN is empty or unset: the live view needs a token for the page's actions; "
            "start the run with `knee-ctl run --live` (it makes one), or set KNEE_LIVE_TOKEN to a long random string"
        )
    interp = build_interpreter(resolved)  # the constraint and the arm, as the host builds them
    feed = LiveFeed(interp.constraint)
    reader = _native.ReaderPort(prefix, "knee-live", draws=True)
    try:
        server = LiveServer(feed, resolved, prefix, token, port, interp.arm)
    except OSError as e:
        raise LiveViewError(f"port {port} on 127.0.0.1: {e.strerror}; give another with --port, or --port 0 for any free one") from None
    role.emit(live=server.start())
    # The writers this process owns, for the gates of the target (hand) and the host (constraint).
    role.emit(ready=prefix, publishers={"hand": server.hand_publisher_id(), "constraint": reader.publisher_id})
    pump = DpmPump(reader, feed)
    try:
        while not (Stop.requested or pump.final):
            pump.turn(TURN_S)
    finally:
        pump.close()
        server.stop()


def main(argv: list[str] | None = None) -> int:
    ap = role.parser("knee_ctl.processes.live", __doc__)
    ap.add_argument("--port", required=True, type=int, help="serve on 127.0.0.1 at this port (0: any free one)")
    args = ap.parse_args(argv)
    from knee_ctl.log import configure

    configure("knee-ctl live")  # the level the command line chose, inherited
    # Niced behind the handpiece as well: a page is the least urgent work of a run.
    resolved = role.start(args.config, "live view", LIVE_NICE, args.config_sha256)
    return role.finish(lambda: run_live(resolved, args.prefix, args.port, os.environ.get("KNEE_LIVE_TOKEN", "")), None, ((LiveViewError, "live view", 7),))


if __name__ == "__main__":
    sys.exit(main())
