"""The live view's hand relay: the one thread that owns the `hand` publisher (iceoryx2 ports
belong to one thread); the HTTP threads leave the newest hand from the page here, and a hand
whose page falls quiet lets go."""

from __future__ import annotations

import contextlib
import math
import threading
import time

from knee_ctl import _native

#: A held hand that hears nothing from its page for this long lets go (a closed tab).
HAND_TIMEOUT_S = 1.0


class HandRelay:
    """Owns the `hand` publisher; the HTTP threads leave the newest hand here."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.wanted: tuple[list[float], bool, float] | None = None
        self.sent: tuple[list[float], bool] = ([math.nan] * 3, False)
        self.wake = threading.Event()
        self.stopping = False
        self.error: str | None = None
        #: Set once the publisher is open (or failed): its id goes to the target's gate.
        self.opened = threading.Event()
        self.publisher_id: str | None = None

    def request(self, anchor: list[float], on: bool) -> None:
        self.wanted = (anchor, on, time.monotonic())
        self.wake.set()

    def shown(self) -> tuple[list[float] | None, bool]:
        a, on = self.sent
        return (None if math.isnan(a[0]) else a), on

    def run(self) -> None:
        try:
            port = _native.HandPort(self.prefix, "knee-live-hand")
        except _native.DpmError as e:
            self.error = str(e)
            self.opened.set()
            return
        self.publisher_id = port.publisher_id
        self.opened.set()
        last = None
        while not self.stopping:
            self.wake.wait(0.1)
            self.wake.clear()
            w = self.wanted
            if w is None:
                continue
            anchor, on, when = w
            if on and time.monotonic() - when > HAND_TIMEOUT_S:
                on = False  # the page went quiet mid-drag: the hand lets go
            if (anchor, on) != last:
                try:
                    port.publish(anchor, on)
                except _native.DpmError as e:
                    self.error = str(e)  # the page is told on its next hand request
                    return
                last = (anchor, on)
                self.sent = (anchor, on)
        if last and last[1]:
            with contextlib.suppress(_native.DpmError):  # the run is ending: the target is going away with it
                port.publish(last[0], False)
