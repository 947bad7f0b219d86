"""The Foxglove viewer's front door: a TCP relay that checks each WebSocket upgrade before it
reaches the Foxglove SDK's server (which checks nothing), in the viewer's own process.

- ``Origin``: a browser names the page that opens a WebSocket; one from any page but the
  Foxglove app's (``ALLOWED_ORIGINS``) is refused (403), so a web page on this machine cannot
  read the telemetry. A client that is no browser sends no Origin and is let in.
- ``Host``: 127.0.0.1 or localhost at the gate's port (a rebound DNS name carries its own).
- At most ``MAX_CLIENTS`` at once; one more takes the place of the client furthest behind
  (the most bytes waiting to be sent to it, else the oldest), so a viewer can always
  reconnect, however many clients hold the streams. Each client's bytes in flight are
  bounded (the relay waits for a slow reader; the SDK then drops that client's oldest
  messages, never the file's, which is another process's).

The SDK's server listens on another loopback port, which the relay alone is meant to use:
it is ephemeral and unadvertised, but a process of this machine that finds it is not checked.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from dataclasses import dataclass, field

ALLOWED_ORIGINS = frozenset({"https://app.foxglove.dev", "https://studio.foxglove.dev"})
MAX_CLIENTS = 16
#: A request head: at most this long, within this time.
HEAD_BYTES = 8192
HEAD_S = 2.0
#: Bytes read from one side before the other has taken them (asyncio's stream buffers).
PIPE_BYTES = 256 * 1024


@dataclass
class _Client:
    writer: asyncio.StreamWriter
    since: float
    tasks: list[asyncio.Task[None]] = field(default_factory=list)

    def behind(self) -> int:
        t = self.writer.transport
        return t.get_write_buffer_size() if t is not None and not t.is_closing() else 0


class OriginGate:
    """Relays 127.0.0.1:`port` (0: any free one) to the SDK server at `upstream_port`."""

    def __init__(self, upstream_port: int, port: int, allowed: frozenset[str] = ALLOWED_ORIGINS, max_clients: int = MAX_CLIENTS):
        self.upstream_port, self.allowed, self.max_clients = upstream_port, allowed, max_clients
        self.clients: list[_Client] = []
        self.refused = {"origin": 0, "host": 0, "head": 0}
        self.evicted = 0
        self._loop = asyncio.new_event_loop()
        # Bound here, so that a taken port is the caller's OSError.
        self._server = self._loop.run_until_complete(asyncio.start_server(self._serve, "127.0.0.1", port, limit=PIPE_BYTES))
        self.port: int = self._server.sockets[0].getsockname()[1]
        self._thread = threading.Thread(target=self._loop.run_forever, name="foxglove-gate", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def stop(self) -> None:
        async def close() -> None:
            self._server.close()
            for c in list(self.clients):
                c.writer.close()
            for c in list(self.clients):
                for t in c.tasks:
                    t.cancel()

        with contextlib.suppress(RuntimeError):
            asyncio.run_coroutine_threadsafe(close(), self._loop).result(5.0)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)

    def _check(self, head: bytes) -> str | None:
        """Why the request head is refused, or None."""
        lines = head.decode("latin-1").split("\r\n")
        headers = {}
        for line in lines[1:]:
            name, sep, value = line.partition(":")
            if sep:
                headers[name.strip().lower()] = value.strip()
        if headers.get("host") not in (f"127.0.0.1:{self.port}", f"localhost:{self.port}"):
            self.refused["host"] += 1
            return "Host: connect to 127.0.0.1 or localhost"
        origin = headers.get("origin")
        if origin is not None and origin not in self.allowed:
            self.refused["origin"] += 1
            return f"Origin {origin[:80]}: only the Foxglove app ({', '.join(sorted(self.allowed))}) or a client that is no browser may read this run"
        return None

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_S)
        except (TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError):
            self.refused["head"] += 1
            writer.close()
            return
        if len(head) > HEAD_BYTES:
            self.refused["head"] += 1
            writer.close()
            return
        if (why := self._check(head)) is not None:
            body = why.encode()
            writer.write(b"HTTP/1.1 403 Forbidden\r\nContent-Type: text/plain\r\nConnection: close\r\nContent-Length: %d\r\n\r\n%s" % (len(body), body))
            with contextlib.suppress(ConnectionError):
                await writer.drain()
            writer.close()
            return
        if len(self.clients) >= self.max_clients:
            # The client furthest behind (or the oldest) gives its place: a viewer always gets in.
            out = max(self.clients, key=lambda c: (c.behind(), -c.since))
            self.evicted += 1
            out.writer.close()
            for t in out.tasks:
                t.cancel()
            self.clients.remove(out)
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port, limit=PIPE_BYTES)
        except OSError:
            writer.close()
            return
        client = _Client(writer, time.monotonic())
        self.clients.append(client)
        up_writer.write(head)
        client.tasks = [asyncio.ensure_future(_pipe(up_reader, writer)), asyncio.ensure_future(_pipe(reader, up_writer))]
        try:
            await asyncio.wait(client.tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in client.tasks:
                t.cancel()
            for w in (writer, up_writer):
                w.close()
            if client in self.clients:
                self.clients.remove(client)


async def _pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
    """Bytes from `src` to `dst`, waiting for `dst` to take them (the bound on bytes in flight)."""
    with contextlib.suppress(ConnectionError, asyncio.CancelledError):
        while data := await src.read(65536):
            dst.write(data)
            await dst.drain()
