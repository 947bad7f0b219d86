"""The live Foxglove server takes a client of either name of the protocol: `foxglove.sdk.v1`
(the SDK's) and `foxglove.websocket.v1` (older Foxglove Studio, Lichtblick before late 2025,
third-party clients), each getting its own name back and the server's advertisements."""

from __future__ import annotations

import asyncio
import json

import pytest
import websockets
from websockets.typing import Subprotocol

from knee_ctl.config.scenario import load
from knee_ctl.recording.mcap_writer import Recording
from knee_ctl.recording.subprotocols import NEW, OLD, _offered, _renamed


async def _hello(url: str, offer: list[str]) -> tuple[str | None, list[dict]]:
    async with websockets.connect(url, subprotocols=[Subprotocol(p) for p in offer], open_timeout=20, max_size=None) as ws:
        got: list[dict] = []
        while not any(m.get("op") == "advertise" for m in got):
            msg = await asyncio.wait_for(ws.recv(), 20)
            if isinstance(msg, str):
                got.append(json.loads(msg))
        return ws.subprotocol, got


@pytest.fixture
def viewer():
    rec = Recording(None, load(None), "run", port=0)
    yield rec
    rec.close()


@pytest.mark.parametrize("offer", [[NEW], [OLD], [OLD, NEW]])
def test_a_client_of_each_subprotocol_connects(viewer, offer):
    assert viewer.url is not None
    agreed, got = asyncio.run(_hello(viewer.url, offer))
    assert agreed == offer[-1] if NEW in offer else agreed == OLD
    assert got[0]["op"] == "serverInfo" and got[0]["name"] == "knee-ctl"
    topics = {c["topic"] for m in got if m["op"] == "advertise" for c in m["channels"]}
    assert "/tf" in topics, topics


def test_a_client_of_neither_is_refused(viewer):
    assert viewer.url is not None
    with pytest.raises(websockets.exceptions.InvalidStatus):
        asyncio.run(_hello(viewer.url, ["something.else.v1"]))


def test_the_port_of_another_program_is_refused_in_one_line(viewer):
    port = int(viewer.url.rsplit(":", 1)[1]) if viewer.url else 0
    with pytest.raises(RuntimeError, match="Address already in use"):
        Recording(None, load(None), "run", port=port)


def test_only_the_subprotocol_header_is_renamed():
    head = b"GET / HTTP/1.1\r\nHost: x\r\nSec-WebSocket-Protocol: foxglove.websocket.v1, other\r\nX-Note: foxglove.websocket.v1\r\n\r\n"
    out = _renamed(head, OLD, NEW)
    assert _offered(out) == [NEW, "other"] and b"X-Note: foxglove.websocket.v1" in out
