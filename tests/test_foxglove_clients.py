"""Live viewers can never starve the recording: Foxglove's clients are served by a viewer
process of its own, so 200 clients that subscribe to every channel and then stop reading
leave run.mcap whole (every tick, every host cycle)."""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import threading
import time

import pytest
import websockets
from websockets.typing import Subprotocol

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

CLIENTS = 200


async def _greedy_clients(url: str, n: int, hold_s: float) -> int:
    """`n` clients that take the server's advertisements, subscribe to every channel, then
    read nothing more for `hold_s`; returns how many got in."""

    async def one(i: int) -> bool:
        try:
            async with websockets.connect(url, subprotocols=[Subprotocol("foxglove.sdk.v1")], open_timeout=20, max_size=None) as ws:
                channels: list[int] = []
                end = time.monotonic() + 5
                while not channels and time.monotonic() < end:
                    msg = await asyncio.wait_for(ws.recv(), 5)
                    if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                        channels = [c["id"] for c in json.loads(msg)["channels"]]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": k, "channelId": c} for k, c in enumerate(channels)]}))
                await asyncio.sleep(hold_s)  # and never read: the server's queue for it fills
                return True
        except (TimeoutError, OSError, websockets.WebSocketException):
            return False

    return sum(await asyncio.gather(*(one(i) for i in range(n))))


def test_two_hundred_foxglove_clients_do_not_cost_the_recording_a_message(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "knee_ctl.cli.main", "run", "--foxglove", "--port", "0", "--duration", "8", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    url: list[str] = []
    lines: list[str] = []

    def read() -> None:
        assert p.stderr is not None
        for line in p.stderr:
            lines.append(line)
            m = re.search(r"ws://127\.0\.0\.1:\d+", line)
            if m and not url:
                url.append(m.group(0))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 60
    while not url and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.1)
    try:
        assert url, "".join(lines)[-2000:]
        connected = asyncio.run(_greedy_clients(url[0], CLIENTS, hold_s=6.0))
        p.wait(120)
        reader.join(10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
        if p.stderr is not None:
            p.stderr.close()  # whatever the end: a pipe left open is another test's warning
    assert p.returncode == 0, "".join(lines)[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    rec, derived = summary["recorder"], summary["derived"]
    assert connected >= CLIENTS // 2, f"only {connected} clients got in: the test did not load the server"
    assert rec["telemetry_blocks_lost"] == 0 and derived["recording_complete"]
    assert derived["telemetry_rows"] == summary["ticks"], (derived, summary["ticks"])
    assert derived["host_cycles"] >= summary["host_cycles"] - 1, (derived, summary["host_cycles"])
    print(
        f"\n[{connected} Foxglove clients] recorded {derived['telemetry_rows']} of {summary['ticks']} ticks, {derived['host_cycles']} of {summary['host_cycles']} host cycles, "
        f"blocks lost {rec['telemetry_blocks_lost']}, missed host cycles {summary['missed_host_cycles']}"
    )
