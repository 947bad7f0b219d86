"""Both names of the Foxglove WebSocket protocol on one port.

The SDK's server accepts only the subprotocol ``foxglove.sdk.v1``; clients from before it took
that name (older Foxglove Studio, Lichtblick before its late-2025 release, the protocol's
third-party clients) offer ``foxglove.websocket.v1``, the same protocol under its former name,
and get HTTP 400. This bridge listens where the user asked, and relays each connection to the
SDK's server on a private port: a client that offers only the old name has it replaced by the
new one in its handshake, and gets its own name back in the answer; after the handshake the
bytes pass unchanged (a WebSocket frame does not carry the subprotocol's name, and the
handshake's accept key depends only on the client's key).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import threading

OLD, NEW = "foxglove.websocket.v1", "foxglove.sdk.v1"
#: A handshake longer than this is no browser's or library's: refused.
HANDSHAKE_MAX_BYTES = 16 << 10
_HEADER = re.compile(rb"^(sec-websocket-protocol:[ \t]*)(.*)$", re.I | re.M)


def _offered(head: bytes) -> list[str]:
    return [p.strip() for m in _HEADER.finditer(head) for p in m[2].decode("latin-1").rstrip("\r").split(",")]


def _renamed(head: bytes, old: str, new: str) -> bytes:
    """`head` with the subprotocol `old` named `new` in its Sec-WebSocket-Protocol headers."""
    return _HEADER.sub(lambda m: m[1] + re.sub(rb"(?<![\w.])" + re.escape(old.encode()) + rb"(?![\w.])", new.encode(), m[2]), head)


class SubprotocolBridge:
    """Listens on 127.0.0.1:`port` (0: any free one) and relays to the SDK's server on
    `upstream_port`, in a thread of its own; `port` is where it listens."""

    def __init__(self, upstream_port: int, port: int = 0, host: str = "127.0.0.1") -> None:
        self.upstream = (host, upstream_port)
        self._loop = asyncio.new_event_loop()
        self._server: asyncio.base_events.Server | None = None
        try:
            self._server = self._loop.run_until_complete(asyncio.start_server(self._serve, host, port, limit=HANDSHAKE_MAX_BYTES))
        except OSError as e:  # the port is another program's: one line, as the SDK says it
            self._loop.close()
            raise RuntimeError(f"{host}:{port}: {os.strerror(e.errno) if e.errno else e}") from None
        self.port: int = self._server.sockets[0].getsockname()[1]
        self._thread = threading.Thread(target=self._loop.run_forever, name="foxglove-subprotocols", daemon=True)
        self._thread.start()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        up_writer: asyncio.StreamWriter | None = None
        try:
            head = await reader.readuntil(b"\r\n\r\n")
            offered = _offered(head)
            old = OLD in offered and NEW not in offered
            up_reader, up_writer = await asyncio.open_connection(*self.upstream, limit=HANDSHAKE_MAX_BYTES)
            up_writer.write(_renamed(head, OLD, NEW) if old else head)
            answer = await up_reader.readuntil(b"\r\n\r\n")
            writer.write(_renamed(answer, NEW, OLD) if old else answer)
            await asyncio.gather(self._pump(reader, up_writer), self._pump(up_reader, writer))
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, OSError):
            pass  # a client that left, or a handshake no client sends: the connection ends
        finally:
            for w in (writer, up_writer):
                if w is not None:
                    with contextlib.suppress(Exception):
                        w.close()

    @staticmethod
    async def _pump(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
        try:
            while data := await src.read(1 << 16):
                dst.write(data)
                await dst.drain()  # a client that stops reading holds only its own relay
        finally:
            with contextlib.suppress(Exception):
                dst.close()

    def stop(self) -> None:
        """Stops listening and ends every relayed connection."""

        async def _close() -> None:
            assert self._server is not None
            self._server.close()
            for task in asyncio.all_tasks():
                if task is not asyncio.current_task():
                    task.cancel()

        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(_close(), self._loop).result(timeout=5)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)
        with contextlib.suppress(RuntimeError):
            self._loop.close()
