"""The live view's server without a browser: the host loop's part played by a lockstep loop
(the same interpreter and feed), the server's guards and the constraint swap between cycles."""

import http.client
import json
import math
import os
import socket
import threading
import time
import urllib.request

import numpy as np
import pytest

from knee_ctl import _native
from knee_ctl.wire.messages import StateView
from knee_ctl.live.feed import LiveFeed
from knee_ctl.live.server import LiveServer
from knee_ctl.control.host_cycle import run_cycle
from knee_ctl.config.scenario import build_interpreter, native_args, with_spring_hand

TOKEN = "test-token"


@pytest.fixture
def live(default_resolved):
    r, _ = with_spring_hand(default_resolved)
    interp = build_interpreter(r)
    feed = LiveFeed(interp.constraint)
    prefix = f"lv{os.getpid()}"
    server = LiveServer(feed, r, prefix, TOKEN, 0, interp.arm)
    server.start()
    stop = threading.Event()

    def host_loop():  # the host's cycle, on simulated time (a Lockstep stays in its thread)
        sim = _native.Lockstep(*native_args(r), r.rates.host_delay_ticks)
        while not stop.is_set():
            state = StateView(sim.state())
            run_cycle(interp, state, state.time_s, sim.step, feed=feed)
            time.sleep(0.002)

    t = threading.Thread(target=host_loop, daemon=True)
    t.start()
    yield server, feed, interp, r
    stop.set()
    t.join(5)
    server.stop()
    _native.remove_run_files(prefix)


def _request(server, method, path, body=None, token=TOKEN, host=None):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
    headers = {"Content-Type": "application/json"}
    if token:
        headers["X-Knee-Token"] = token
    if host:
        headers["Host"] = host
    conn.request(method, path, body=None if body is None else json.dumps(body), headers=headers)
    r = conn.getresponse()
    data = r.read()
    conn.close()
    return r.status, data


def _first_frame(server):
    with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/api/stream", timeout=5) as s:
        for line in s:
            if line.startswith(b"data: "):
                return json.loads(line[6:])


def test_the_page_and_its_frames_are_served(live):
    server, feed, interp, r = live
    code, page = _request(server, "GET", "/")
    assert code == 200 and b"live.js" in page
    f = _first_frame(server)
    assert f["zone"] == 1 and len(f["x_m"]) == 3 and f["timing_us"]["tick_period"] > 0
    c = json.loads(_request(server, "GET", "/api/constraint")[1])
    assert sorted(o["label"] for o in c["outlines"]) == ["zone I/II", "zone II/III"]
    outer = np.array(next(o["points_m"] for o in c["outlines"] if o["label"] == "zone II/III"))
    assert np.allclose(np.hypot(*(outer - c["centre_m"]).T), 0.02, atol=1e-5)  # the 20 mm circle


def test_actions_need_the_token_and_the_local_host(live):
    server, feed, interp, r = live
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


def test_a_drawn_constraint_is_swapped_in_between_cycles_or_refused(live):
    server, feed, interp, r = live
    _first_frame(server)
    cx, cy = r.constraint["centre_m"]
    hexagon = [[cx + 0.016 * math.cos(a), cy + 0.016 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)]
    before = interp.constraint
    code, body = _request(server, "POST", "/api/constraint", {"points_m": hexagon})
    assert code == 200, body
    assert interp.constraint is not before and feed.constraint_version == 1
    assert json.loads(_request(server, "GET", "/api/constraint")[1])["version"] == 1
    # Beyond the target's position-monitor region (fixed for the run).
    code, body = _request(server, "POST", "/api/constraint", {"points_m": [[x + 0.02, y] for x, y in hexagon]})
    assert code == 422 and b"monitor" in body
    code, body = _request(server, "POST", "/api/constraint", {"points_m": hexagon[:3]})
    assert code == 400 and b"at least 4" in body
    assert feed.constraint_version == 1 and len(feed.history) == 1


def test_a_reply_before_the_body_is_read_closes_the_connection(live):
    """HTTP/1.1 keep-alive: a refused POST's unread body must not be taken for a next request."""
    server, feed, interp, r = live
    host = f"127.0.0.1:{server.port}"
    smuggled = f"GET /api/config HTTP/1.1\r\nHost: {host}\r\n\r\n".encode()
    for headers in (
        f"X-Knee-Token: wrong\r\nContent-Type: application/json\r\n",  # 403
        f"X-Knee-Token: {TOKEN}\r\nContent-Type: text/plain\r\n",  # 415
    ):
        request = (f"POST /api/hand HTTP/1.1\r\nHost: {host}\r\n{headers}Content-Length: {len(smuggled)}\r\n\r\n").encode() + smuggled
        with socket.create_connection(("127.0.0.1", server.port), timeout=3) as s:
            s.sendall(request)
            got = b""
            try:
                while chunk := s.recv(65536):
                    got += chunk
            except socket.timeout:
                pytest.fail(f"the server kept the connection open after {got[:40]!r}")
        assert got.startswith(b"HTTP/1.1 4") and got.count(b"HTTP/1.1 ") == 1, got


def test_the_cut_region_is_served_whole_or_from_a_point(live):
    server, feed, interp, r = live
    end = time.monotonic() + 5
    while len(server.frames.cut) == 0 and time.monotonic() < end:  # the spindle runs from the start
        time.sleep(0.02)
    whole = json.loads(_request(server, "GET", "/api/cut")[1])
    n = whole["count"]
    assert n >= 1 and whole["from"] == 0 and len(whole["cut"]) == n and len(whole["cut"][0]) == 3
    part = json.loads(_request(server, "GET", f"/api/cut?from={n - 1}")[1])
    assert part["from"] == n - 1 and part["cut"][0] == whole["cut"][n - 1]  # the region only grows
    assert _request(server, "GET", "/api/cut?from=1000000000")[0] == 400
    assert _request(server, "GET", "/api/cut?from=x")[0] == 400
