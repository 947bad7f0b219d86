"""The live view's HTTP side: the standard library's ThreadingHTTPServer with a cap on
connections (and slots kept for the page's own), and the request handler that guards every
request (Host, Origin, token, body bounds) before it asks the LiveServer
(knee_ctl.live.server) for an answer.

GET  /                 the page (index.html, live.js, live.css)
GET  /api/config       fixed facts of the run (monitor region, z-range, hand model)
GET  /api/constraint   the constraint in force: zone boundaries at the cutter's height
GET  /api/cut[?from=N]  the cut region from its N-th entry on (all without from): the cutter's path, or with a workpiece the material removed (config.cut_kind)
GET  /api/stream       Server-Sent Events, one frame per 1/FRAME_HZ s
POST /api/hand         {"x_m", "y_m", ["z_m"], "on_handle"}: the mouse's hand (eq. 5.49's X_E2)
POST /api/constraint   {"points_m": [[x, y], ...]}: a new closed constraint
Every /api/ request needs the run's token, in the X-Knee-Token header or (for the stream,
which a browser's EventSource opens without headers) as ?token= (else 403); a request with
an Origin other than the page's own is refused (403). The server holds at most
LIVE_MAX_CONNECTIONS connections (more get 503) and closes one idle for LIVE_IDLE_TIMEOUT_S;
beyond them, a connection whose first request carries the run's token (the page's own: in
X-Knee-Token, ?token= or, for its style sheet and script, the Referer's ?token=) takes one of
TOKEN_SLOTS more, so connections that hold the cap without the token never lock the page out;
a body is at most LIVE_BODY_MAX_BYTES and LIVE_JSON_MAX_DEPTH deep (bounds:
knee_ctl.config.input_bounds), else 400 with a one-line reason.
"""

from __future__ import annotations

import contextlib
import hmac
import json
import socket
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Protocol

from knee_ctl.config import input_bounds as inputs
from knee_ctl.live.frames import Frames


class Answers(Protocol):
    """What the handler asks of the live view (knee_ctl.live.server.LiveServer)."""

    port: int
    token: str
    stopping: bool
    frames: Frames
    static: dict[str, tuple[bytes, str]]

    def config(self) -> dict[str, Any]: ...
    def constraint(self) -> dict[str, Any]: ...
    def set_hand(self, body: dict[str, Any]) -> tuple[int, dict[str, Any]]: ...
    def set_constraint(self, body: dict[str, Any]) -> tuple[int, dict[str, Any]]: ...


MAX_BODY = inputs.LIVE_BODY_MAX_BYTES
#: Connections waiting to be accepted (the standard library's default is 5).
LISTEN_BACKLOG = 128
#: Beyond LIVE_MAX_CONNECTIONS: connections kept for requests that carry the run's token, and
#: how many over-cap connections may be looked at (their first request head, up to
#: PEEK_BYTES, for PEEK_S at most) for it at once.
TOKEN_SLOTS = 8
PEEK_SLOTS = 64
PEEK_S = 0.5
PEEK_BYTES = 8192


def head_tokens(head: bytes) -> list[str]:
    """The tokens a request head offers: X-Knee-Token, ?token= in its target or its Referer."""
    lines = head.split(b"\r\n\r\n", 1)[0].decode("latin-1").split("\r\n")
    found = []
    parts = lines[0].split(" ")
    urls = [parts[1]] if len(parts) >= 2 else []
    for line in lines[1:]:
        name, _, value = line.partition(":")
        if name.strip().lower() == "x-knee-token":
            found.append(value.strip())
        elif name.strip().lower() == "referer":
            urls.append(value.strip())
    for url in urls:
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)
        found += query.get("token", [])
    return found


class CappedServer(ThreadingHTTPServer):
    """Threads per connection, at most LIVE_MAX_CONNECTIONS at a time: one more is answered
    503 and closed at once, so a flood of connections cannot hold the process's threads."""

    request_queue_size = LISTEN_BACKLOG
    daemon_threads = True

    def __init__(self, *args: Any, token: str = "", **kwargs: Any) -> None:
        self.slots = threading.BoundedSemaphore(inputs.LIVE_MAX_CONNECTIONS)
        self.token_slots = threading.BoundedSemaphore(TOKEN_SLOTS)
        self.peek_slots = threading.BoundedSemaphore(PEEK_SLOTS)
        self.token = token
        self.refused_connections = 0
        super().__init__(*args, **kwargs)

    def _refuse_over_cap(self, request: socket.socket) -> None:
        self.refused_connections += 1
        body = json.dumps({"error": f"the live view serves at most {inputs.LIVE_MAX_CONNECTIONS} connections at a time; close a page"}).encode()
        head = f"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nContent-Length: {len(body)}\r\nConnection: close\r\n\r\n"
        with contextlib.suppress(OSError):
            request.settimeout(1.0)
            request.sendall(head.encode() + body)
        self.shutdown_request(request)

    def _carries_token(self, request: socket.socket) -> bool:
        """The connection's first request head (peeked: left in the socket for the handler)
        offers the run's token."""
        head = b""
        end = time.monotonic() + PEEK_S
        with contextlib.suppress(OSError):
            while b"\r\n\r\n" not in head and len(head) < PEEK_BYTES and (left := end - time.monotonic()) > 0:
                request.settimeout(left)
                more = request.recv(PEEK_BYTES, socket.MSG_PEEK)
                if len(more) <= len(head):  # closed, or nothing new yet: wait a moment
                    if not more:
                        return False
                    time.sleep(0.01)
                head = more
        return bool(self.token) and any(hmac.compare_digest(t.encode(), self.token.encode()) for t in head_tokens(head))

    def _over_cap(self, request: socket.socket, client_address: Any) -> None:
        """A connection beyond the cap: served in a token slot if it carries the token."""
        try:
            if self._carries_token(request) and self.token_slots.acquire(blocking=False):
                try:
                    request.settimeout(None)
                    self.finish_request(request, client_address)
                except Exception:  # noqa: BLE001 (as the standard library's handle_error: the connection ends)
                    pass
                finally:
                    self.token_slots.release()
                    self.shutdown_request(request)
                return
            self._refuse_over_cap(request)
        finally:
            self.peek_slots.release()

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self.slots.acquire(blocking=False):
            if not self.peek_slots.acquire(blocking=False):
                self._refuse_over_cap(request)
                return
            threading.Thread(target=self._over_cap, args=(request, client_address), name="live-over-cap", daemon=True).start()
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self.slots.release()
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.slots.release()


def handler_for(live: Answers) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "knee-ctl-live"
        protocol_version = "HTTP/1.1"
        #: The socket's timeout: a connection that sends nothing (or reads nothing) this long is closed.
        timeout = inputs.LIVE_IDLE_TIMEOUT_S

        def log_message(self, format: str, *args: Any) -> None:  # the terminal belongs to the progress display
            pass

        def _host_ok(self) -> bool:
            # DNS rebinding: a page from elsewhere that resolves to 127.0.0.1 carries its own Host.
            host = self.headers.get("Host", "")
            return host in (f"127.0.0.1:{live.port}", f"localhost:{live.port}")

        def _send(self, code: int, body: bytes | list[bytes], ctype: str, close: bool = False) -> None:
            parts = [body] if isinstance(body, bytes) else body
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(sum(len(p) for p in parts)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            if close:
                self.send_header("Connection", "close")  # sets close_connection: the request's body is not read
            self.end_headers()
            for p in parts:
                self.wfile.write(p)

        def _json(self, code: int, obj: Any, close: bool = False) -> None:
            self._send(code, json.dumps(obj).encode(), "application/json", close)

        def _refuse(self, code: int, error: str) -> None:
            """A reply before the request's body is read: the connection closes after it, or
            the unread body would be taken for the next request (HTTP/1.1 keep-alive)."""
            self._json(code, {"error": error}, close=True)

        def _origin_ok(self) -> bool:
            # A page from another site may send requests here; the browser names it in Origin.
            origin = self.headers.get("Origin")
            return origin is None or origin in (f"http://127.0.0.1:{live.port}", f"http://localhost:{live.port}")

        def _token_ok(self) -> bool:
            token = self.headers.get("X-Knee-Token")
            if token is None:
                query = urllib.parse.parse_qs(self.path.split("?", 1)[1] if "?" in self.path else "")
                token = (query.get("token") or [""])[0]
            return hmac.compare_digest(token.encode(), live.token.encode())

        def _guard(self) -> bool:
            """The checks every request passes (False: refused, the reply sent)."""
            if not self._host_ok():
                self._refuse(403, "Host header: open the page at 127.0.0.1 or localhost")
            elif not self._origin_ok():
                self._refuse(403, "Origin: requests come only from the live view's own page")
            elif self.path.startswith("/api/") and not self._token_ok():
                self._refuse(403, "token: missing or wrong; send X-Knee-Token (or ?token=) as in the URL printed by knee-ctl run --live")
            else:
                return True
            return False

        def _has_body(self) -> bool:
            return self.headers.get("Content-Length", "0").strip() not in ("", "0") or "Transfer-Encoding" in self.headers

        def do_GET(self) -> None:
            if self._has_body():
                self.close_connection = True  # a GET's body is never read
            if not self._guard():
                return None
            path = self.path.split("?", 1)[0]
            if path in live.static:
                body, ctype = live.static[path]
                return self._send(200, body, ctype)
            if path == "/api/config":
                return self._json(200, live.config())
            if path == "/api/constraint":
                return self._json(200, live.constraint())
            if path == "/api/cut":
                return self._cut()
            if path == "/api/stream":
                return self._stream()
            return self._json(404, {"error": f"{path}: no such page"})

        def _cut(self) -> None:
            query = self.path.split("?", 1)[1] if "?" in self.path else ""
            start = 0
            for item in query.split("&"):
                key, _, value = item.partition("=")
                if key == "from":
                    try:
                        start = int(value)
                    except ValueError:
                        start = -1
            try:
                body = live.frames.cut.body(start)
            except ValueError:
                return self._json(400, {"error": f"from={start}: give a point index from 0 to {len(live.frames.cut)}"})
            return self._send(200, body, "application/json")

        def _stream(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("Connection", "close")
            self.end_headers()
            self.close_connection = True
            seen = -1
            live.frames.viewer(+1)
            try:
                while not live.stopping:
                    seen, frame = live.frames.wait_next(seen, 1.0)
                    if frame is None:
                        self.wfile.write(b": waiting for the target\n\n")
                    else:
                        self.wfile.write(b"data: " + frame + b"\n\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError, OSError):
                return
            finally:
                live.frames.viewer(-1)

        def do_POST(self) -> None:
            if not self._guard():
                return None
            if "X-Knee-Token" not in self.headers:  # an action's token comes in its header, not in a link
                return self._refuse(403, "X-Knee-Token: missing; use the page at the URL printed by knee-ctl run --live")
            if not self.headers.get("Content-Type", "").startswith("application/json"):
                return self._refuse(415, "Content-Type: send application/json")
            if "Transfer-Encoding" in self.headers:
                return self._refuse(411, "Transfer-Encoding: not accepted; send the body with a Content-Length")
            try:
                n = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                n = -1
            if not 0 < n <= MAX_BODY:
                return self._refuse(400, f"Content-Length: give a JSON body of 1 to {MAX_BODY} bytes")
            try:
                raw = self.rfile.read(n)
            except TimeoutError:
                return self._refuse(408, f"body: fewer than the {n} bytes of Content-Length came within {inputs.LIVE_IDLE_TIMEOUT_S:g} s")
            if len(raw) < n:
                return self._refuse(400, f"body: {len(raw)} of the {n} bytes of Content-Length came")
            try:
                inputs.json_depth(raw, inputs.LIVE_JSON_MAX_DEPTH, "body")
                body = json.loads(raw)
            except inputs.InputError as e:
                return self._json(400, {"error": str(e)})
            except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
                return self._json(400, {"error": f"body: not valid JSON ({inputs.one_line(str(e), 120)})"})
            if not isinstance(body, dict):
                return self._json(400, {"error": "body: give a JSON object"})
            path = self.path.split("?", 1)[0]
            if path == "/api/hand":
                return self._json(*live.set_hand(body))
            if path == "/api/constraint":
                return self._json(*live.set_constraint(body))
            return self._json(404, {"error": f"{path}: no such action"})

    return Handler
