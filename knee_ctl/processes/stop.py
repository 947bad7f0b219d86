"""Ctrl-C or SIGTERM in a role's process: finish cleanly instead of dying mid-cycle.

Each process's loop checks ``Stop.requested`` once a turn; the launcher signals the host, and
the others end when they see the target's final state (or on their own signal).
"""

from __future__ import annotations

import signal
from types import FrameType


class Stop:
    requested = False

    @classmethod
    def install(cls) -> None:
        def handler(signum: int, frame: FrameType | None) -> None:
            cls.requested = True

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
