"""The live view's server without a browser, against a real run (`knee-ctl run --live`: the
target, host, handpiece and live view as their own processes): the page and its frames, the
server's guards, and a drawn constraint sent to the host, checked there and swapped in
between two cycles, or refused."""

import http.client
import json
import math
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from dataclasses import dataclass

import numpy as np
import pytest

from knee_ctl.config import scenario

pytestmark = pytest.mark.realtime


@dataclass
class _Live:
    port: int
    token: str
    proc: subprocess.Popen
    out: object


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    yield from _live_run(tmp_path_factory)


@pytest.fixture
def other_live(tmp_path_factory, live):
    """A run of its own, for a test that holds the server for long or ends its run. The
    module's run ends first: two runs at once on a two-CPU machine are refused (their target
    loops would share a CPU), so the tests that use this one come last in the file."""
    if live.proc.poll() is None:
        live.proc.send_signal(signal.SIGINT)
        live.proc.wait(60)
    yield from _live_run(tmp_path_factory)


def _live_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("live") / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "knee_ctl.cli.main", "run", "--live", "--port", "0", "--duration", "120", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    found: dict = {}
    ready = threading.Event()

    def read():
        for line in proc.stderr:
            m = re.search(r"http://127\.0\.0\.1:(\d+)/\?token=([\w-]+)", line)
            if m and not ready.is_set():
                found.update(port=int(m.group(1)), token=m.group(2))
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert ready.wait(60), "no live-view URL"
    live = _Live(found["port"], found["token"], proc, out)
    yield live
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        proc.wait(60)
    reader.join(10)
    proc.stderr.close()


def _request(server, method, path, body=None, token="", host=None, origin=None, raw=None):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
    headers = {"Content-Type": "application/json"}
    token = server.token if token == "" else token
    if token:
        headers["X-Knee-Token"] = token
    if host:
        headers["Host"] = host
    if origin:
        headers["Origin"] = origin
    conn.request(method, path, body=raw if raw is not None else None if body is None else json.dumps(body), headers=headers)
    r = conn.getresponse()
    data = r.read()
    conn.close()
    return r.status, data


def _first_frame(server):
    with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/api/stream?token={server.token}", timeout=10) as s:
        for line in s:
            if line.startswith(b"data: "):
                return json.loads(line[6:])
    return None


def test_the_page_and_its_frames_are_served(live):
    server = live
    code, page = _request(server, "GET", "/")
    assert code == 200 and b"live.js" in page
    f = _first_frame(server)
    assert f["zone"] == 1 and len(f["x_m"]) == 3 and f["timing_us"]["tick_period"] > 0
    c = json.loads(_request(server, "GET", "/api/constraint")[1])
    assert sorted(o["label"] for o in c["outlines"]) == ["zone I/II", "zone II/III"]
    outer = np.array(next(o["points_m"] for o in c["outlines"] if o["label"] == "zone II/III"))
    assert np.allclose(np.hypot(*(outer - c["centre_m"]).T), 0.02, atol=1e-5)  # the 20 mm circle


def test_actions_need_the_token_and_the_local_host(live):
    server = live
    hand = {"x_m": 0.14, "y_m": 0.157, "on_handle": True}
    assert _request(server, "POST", "/api/hand", hand, token=None)[0] == 403
    assert _request(server, "POST", "/api/hand", hand, token="nope")[0] == 403
    assert _request(server, "POST", "/api/hand", hand, host=f"evil.example:{server.port}")[0] == 403
    assert _request(server, "GET", "/api/config", host="evil.example")[0] == 403
    code, body = _request(server, "POST", "/api/hand", {"x_m": 0.14, "y_m": 0.157, "on_handle": "yes"})
    assert code == 400 and b"on_handle" in body
    code, body = _request(server, "POST", "/api/hand", {"x_m": 3.0, "y_m": 0.157, "on_handle": True})
    assert code == 400 and b"x_m" in body
    assert _request(server, "POST", "/api/hand", hand)[0] == 200


GETS = ("/api/config", "/api/constraint", "/api/cut", "/api/stream")
POSTS = {"/api/hand": {"x_m": 0.14, "y_m": 0.157, "on_handle": False}, "/api/constraint": {"points_m": [[0.1, 0.1]] * 4}}


def _status(server, method, path, **kw):
    """The status of one request; a stream is read only to its status line."""
    if path == "/api/stream" and kw.get("token", "") != "" and kw.get("origin") is None:
        token = kw["token"]
        with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
            s.sendall(f"GET /api/stream{'' if token is None else '?token=' + token} HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n\r\n".encode())
            return int(s.recv(64).split()[1])
    return _request(server, method, path, body=POSTS.get(path) if method == "POST" else None, **kw)[0]


def test_every_endpoint_with_the_robots_data_needs_the_token_and_its_own_origin(live):
    """Each endpoint's refusals: no token, a wrong one (header or ?token=), a foreign Origin
    (even with the token), a foreign Host. The page itself carries no data of the robot."""
    server = live
    foreign = "http://evil.example"
    refusals = {}
    for method, paths in (("GET", GETS), ("POST", tuple(POSTS))):
        for path in paths:
            refusals[f"{method} {path}"] = got = {
                "no token": _status(server, method, path, token=None),
                "wrong token": _status(server, method, path, token="nope"),
                "foreign Origin": _status(server, method, path, origin=foreign),
                "foreign Host": _status(server, method, path, host=f"evil.example:{server.port}"),
            }
            assert set(got.values()) == {403}, (method, path, got)
    for path in GETS[:3]:
        assert _request(server, "GET", f"{path}?token={server.token}", token=None)[0] == 200  # the query's token, as the stream's
        assert _request(server, "GET", path, origin=f"http://127.0.0.1:{server.port}")[0] == 200
    assert _status(server, "GET", "/api/stream", token=server.token) == 200
    assert _request(server, "GET", "/", token=None)[0] == 200
    print(json.dumps(refusals, indent=1))


@pytest.mark.parametrize(
    "raw",
    [
        b'{"x_m": 0.14, "y_m":',
        b"[" * 100_000,
        b'{"a":' * 20_000 + b"1" + b"}" * 20_000,
        b"\x00\xff\xfe garbage",
        b'"just a string"',
        b"[1, 2]",
        b'{"x_m": NaN, "y_m": 0, "on_handle": true}',
        b'{"x_m": "\xc3\x28"}',
    ],
    ids=["truncated", "deep-arrays", "deep-objects", "binary", "string", "array", "nan", "bad-utf8"],
)
def test_a_malformed_or_deep_body_gets_a_400_with_a_reason(live, raw):
    server = live
    if len(raw) > 64 * 1024:  # beyond the body's bound: refused on its Content-Length
        raw = raw[: 64 * 1024]
    code, body = _request(server, "POST", "/api/hand", raw=raw)
    assert code == 400, (code, body)
    reason = json.loads(body)["error"]
    assert reason and "\n" not in reason, reason


def test_a_body_shorter_than_its_length_or_too_long_gets_a_reply(live):
    server = live
    host = f"127.0.0.1:{server.port}"
    for length, sent in ((100, b'{"x_m": 1}'), (10**9, b"{}")):
        with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
            s.sendall(f"POST /api/hand HTTP/1.1\r\nHost: {host}\r\nX-Knee-Token: {server.token}\r\nContent-Type: application/json\r\nContent-Length: {length}\r\n\r\n".encode() + sent)
            s.shutdown(socket.SHUT_WR)
            got = s.recv(4096)
        assert got.startswith(b"HTTP/1.1 400"), got


def _hexagon() -> list[list[float]]:
    """A drawing inside the monitor's region: a hexagon of 16 mm about the constraint's centre."""
    cx, cy = scenario.load().constraint["centre_m"]
    return [[cx + 0.016 * math.cos(a), cy + 0.016 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)]


def test_a_drawn_constraint_is_swapped_in_between_cycles_or_refused(live):
    server = live
    _first_frame(server)
    cx, cy = scenario.load().constraint["centre_m"]
    hexagon = _hexagon()
    code, body = _request(server, "POST", "/api/constraint", {"points_m": hexagon})
    assert code == 200, body
    assert json.loads(body)["message"].startswith("new constraint in force from t = ")
    c = json.loads(_request(server, "GET", "/api/constraint")[1])
    assert c["version"] == 1
    outer = np.array(next(o["points_m"] for o in c["outlines"] if o["label"] == "zone II/III"))
    assert np.hypot(*(outer - [cx, cy]).T).max() < 0.0165, "the hexagon is the boundary now, not the 20 mm circle"
    # Beyond the target's position-monitor region (fixed for the run).
    code, body = _request(server, "POST", "/api/constraint", {"points_m": [[x + 0.02, y] for x, y in hexagon]})
    assert code == 422 and b"monitor" in body
    code, body = _request(server, "POST", "/api/constraint", {"points_m": hexagon[:3]})
    assert code == 400 and b"at least 4" in body
    assert json.loads(_request(server, "GET", "/api/constraint")[1])["version"] == 1, "refused drawings change nothing"


def test_a_reply_before_the_body_is_read_closes_the_connection(live):
    """HTTP/1.1 keep-alive: a refused POST's unread body must not be taken for a next request."""
    server = live
    host = f"127.0.0.1:{server.port}"
    smuggled = f"GET /api/config HTTP/1.1\r\nHost: {host}\r\n\r\n".encode()
    for headers in (
        "X-Knee-Token: wrong\r\nContent-Type: application/json\r\n",  # 403
        f"X-Knee-Token: {server.token}\r\nContent-Type: text/plain\r\n",  # 415
    ):
        request = (f"POST /api/hand HTTP/1.1\r\nHost: {host}\r\n{headers}Content-Length: {len(smuggled)}\r\n\r\n").encode() + smuggled
        with socket.create_connection(("127.0.0.1", server.port), timeout=3) as s:
            s.sendall(request)
            got = b""
            try:
                while chunk := s.recv(65536):
                    got += chunk
            except TimeoutError:
                pytest.fail(f"the server kept the connection open after {got[:40]!r}")
        assert got.startswith(b"HTTP/1.1 4") and got.count(b"HTTP/1.1 ") == 1, got


def test_the_cut_region_is_served_whole_or_from_a_point(live):
    server = live
    end = time.monotonic() + 5
    whole = json.loads(_request(server, "GET", "/api/cut")[1])
    while whole["count"] == 0 and time.monotonic() < end:  # the spindle runs from the start
        time.sleep(0.05)
        whole = json.loads(_request(server, "GET", "/api/cut")[1])
    n = whole["count"]
    assert n >= 1 and whole["from"] == 0 and len(whole["cut"]) == n and len(whole["cut"][0]) == 3
    part = json.loads(_request(server, "GET", f"/api/cut?from={n - 1}")[1])
    assert part["from"] == n - 1 and part["cut"][0] == whole["cut"][n - 1]  # the region only grows
    assert _request(server, "GET", "/api/cut?from=1000000000")[0] == 400
    assert _request(server, "GET", "/api/cut?from=x")[0] == 400


@pytest.mark.slow
def test_the_host_swapped_the_drawing_in_and_the_run_ends_well(other_live):
    """A run of its own (no other test's drawing is needed): one drawing swapped in, then
    Ctrl-C ends the run with the live view attached; the host wrote the swap."""
    live = other_live
    _first_frame(live)
    code, body = _request(live, "POST", "/api/constraint", {"points_m": _hexagon()})
    assert code == 200, body
    live.proc.send_signal(signal.SIGINT)
    assert live.proc.wait(60) == 130, "Ctrl-C: interrupted, with the summary written"
    summary = json.loads((live.out / "summary.json").read_text())
    causes = [e["cause"] for e in summary["safe_state_entries"]]
    # The run's last word is the stop; a watchdog trip before it is a VM stall the host re-armed
    # from (the watchdog working), not the drawing's doing.
    assert summary["live_constraints"] == 1 and causes[-1] == "stop" and set(causes) <= {"watchdog", "stop"}, causes
    assert "live_view_exit_code" not in summary
    assert len(json.loads((live.out / "live_constraints.json").read_text())) == 1


def _raw(server, head: str) -> bytes:
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
        s.sendall(f"{head}Host: 127.0.0.1:{server.port}\r\nConnection: close\r\n\r\n".encode())
        got = b""
        while chunk := s.recv(65536):
            got += chunk
    return got


@pytest.mark.slow
def test_connections_are_capped_and_idle_ones_closed(other_live):
    """LIVE_MAX_CONNECTIONS idle connections are held; one more without the run's token gets
    503 at once, while the page's own requests (the token in its header, its query, or the
    Referer of its style sheet and script) still get in; the idle ones are closed by the
    server after LIVE_IDLE_TIMEOUT_S, and the view answers again."""
    from knee_ctl.config.input_bounds import LIVE_IDLE_TIMEOUT_S, LIVE_MAX_CONNECTIONS

    server = other_live
    idle = [socket.create_connection(("127.0.0.1", server.port), timeout=LIVE_IDLE_TIMEOUT_S + 10) for _ in range(LIVE_MAX_CONNECTIONS)]
    try:
        time.sleep(0.5)  # the server has accepted them all
        over = _raw(server, "GET /api/config HTTP/1.1\r\n")
        assert over.startswith(b"HTTP/1.1 503") and b"at most" in over, over
        assert _raw(server, f"GET /api/config HTTP/1.1\r\nX-Knee-Token: wrong{server.token}\r\n").startswith(b"HTTP/1.1 503"), "a wrong token is none"
        # The page itself: its document, its script (the token in the Referer), its API calls.
        page = _raw(server, f"GET /?token={server.token} HTTP/1.1\r\n")
        script = _raw(server, f"GET /live.js HTTP/1.1\r\nReferer: http://127.0.0.1:{server.port}/?token={server.token}\r\n")
        api = _raw(server, f"GET /api/config HTTP/1.1\r\nX-Knee-Token: {server.token}\r\n")
        assert all(r.startswith(b"HTTP/1.1 200") for r in (page, script, api)), (page[:80], script[:80], api[:80])
        t0 = time.monotonic()
        for s in idle:
            assert s.recv(1) == b"", "the server closes an idle connection"
        assert time.monotonic() - t0 < LIVE_IDLE_TIMEOUT_S + 5
    finally:
        for s in idle:
            s.close()
    assert _request(server, "GET", "/api/config")[0] == 200
