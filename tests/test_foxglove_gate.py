"""The Foxglove viewer's gate, with real sockets against a real run's viewer: a page from
another site (its Origin) is refused, the Foxglove app and a client that is no browser get
in, a foreign Host is refused, and with MAX_CLIENTS clients holding the streams unread a new
viewer still gets in."""

from __future__ import annotations

import contextlib
import json
import re
import socket
import subprocess
import sys
import threading
import time

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Origin, Subprotocol

from knee_ctl.recording.gate import MAX_CLIENTS

SDK = Subprotocol("foxglove.sdk.v1")

pytestmark = pytest.mark.realtime


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    from test_foxglove_ports import _unpinned

    tmp = tmp_path_factory.mktemp("gate")
    p = subprocess.Popen(
        [sys.executable, "-m", "knee_ctl.cli.main", "run", "--scenario", str(_unpinned(tmp)), "--foxglove", "--port", "0", "--duration", "25", "--out", str(tmp / "run")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    url: list[str] = []
    lines: list[str] = []

    def read() -> None:
        assert p.stderr is not None
        for line in p.stderr:
            lines.append(line)
            if (m := re.search(r"ws://127\.0\.0\.1:\d+", line)) and not url:
                url.append(m.group(0))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 90
    while not url and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.1)
    assert url, "no Foxglove URL"
    mcap = tmp / "run" / "run.mcap"
    while not (mcap.exists() and mcap.stat().st_size > 60_000) and time.monotonic() < deadline:
        time.sleep(0.1)  # the run under way (a Ctrl-C before the host has started is another test's)
    yield url[0], tmp / "run"
    try:
        p.send_signal(2)
        code = p.wait(60)
        reader.join(10)
    finally:
        if p.stderr is not None:
            p.stderr.close()  # whatever the end: a pipe left open is another test's warning
    assert code in (0, 130), "".join(lines)[-3000:]  # Ctrl-C, or the run had ended


def _advertised(url: str, origin: str | None = None) -> list[dict]:
    with connect(url, subprotocols=[SDK], origin=Origin(origin) if origin is not None else None, open_timeout=20) as ws:
        end = time.monotonic() + 10
        while time.monotonic() < end:
            msg = ws.recv(10)
            if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                return json.loads(msg)["channels"]
    raise AssertionError("no advertise")


@pytest.mark.slow
def test_a_page_from_another_site_is_refused(viewer):
    url, _ = viewer
    with pytest.raises(InvalidStatus) as e:
        _advertised(url, origin="https://evil.example")
    assert e.value.response.status_code == 403 and b"Origin" in e.value.response.body


@pytest.mark.slow
def test_the_foxglove_app_and_a_client_that_is_no_browser_get_in(viewer):
    url, _ = viewer
    assert any(c["topic"] == "/knee/state" for c in _advertised(url))
    assert any(c["topic"] == "/knee/state" for c in _advertised(url, origin="https://app.foxglove.dev"))


@pytest.mark.slow
def test_a_foreign_host_is_refused(viewer):
    url, _ = viewer
    port = int(url.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(b"GET / HTTP/1.1\r\nHost: attacker.example:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\r\n" % port)
        assert s.recv(4096).startswith(b"HTTP/1.1 403")


@pytest.mark.slow
def test_a_viewer_gets_in_while_every_place_is_held_by_clients_that_do_not_read(viewer):
    url, _ = viewer
    with contextlib.ExitStack() as held:
        for _ in range(MAX_CLIENTS):
            ws = held.enter_context(connect(url, subprotocols=[SDK], open_timeout=20, max_size=None))
            channels = []
            while not channels:
                msg = json.loads(ws.recv(10))
                channels = [c["id"] for c in msg.get("channels", [])] if msg.get("op") == "advertise" else []
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": k, "channelId": c} for k, c in enumerate(channels)]}))
            # and never read again
        time.sleep(2.0)  # their streams back up
        t0 = time.monotonic()
        assert any(c["topic"] == "/knee/state" for c in _advertised(url))
        print(f"\n[gate] with {MAX_CLIENTS} clients holding the streams unread, a viewer got in after {time.monotonic() - t0:.2f} s")
