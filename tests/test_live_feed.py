"""The live view's parts without a browser or a running target: a drawn constraint's swap at
both ends (the host builds, checks and swaps it; the live view's server waits for the answer,
its race and its failures), the cut region, the drawn boundary's margin to the position
monitor, the per-constraint figures of the summary and the live view's refusal of an empty
token."""

import itertools
import json
import math

import msgspec
import numpy as np
import pytest
from msgspec.structs import replace

from knee_ctl import _native
from knee_ctl.config.scenario import build_arm, build_constraint, native_world, with_spring_hand, write_resolved
from knee_ctl.control.build import build_interpreter
from knee_ctl.control.drawn import DrawError, build_drawn, monitor_margin_m, parse_points
from knee_ctl.control.swaps import RESULT, ConstraintSwaps
from knee_ctl.live import frames as frames_mod
from knee_ctl.live import server as server_mod
from knee_ctl.live.feed import LiveFeed
from knee_ctl.live.frames import CUT_BLOCK, CUT_MAX_POINTS, CUT_STEP_M, CutRegion
from knee_ctl.live.server import LiveServer
from knee_ctl.run_folder.write import HOST_COLUMNS, summarize
from knee_ctl.wire.messages import COL, STATE, STATE_COLUMNS, StateView


def _hexagon(cx, cy, r):
    return [[cx + r * math.cos(a), cy + r * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)]


@pytest.fixture
def parts(default_resolved):
    r, _ = with_spring_hand(default_resolved)
    interp = build_interpreter(r)
    sim = _native.Lockstep(native_world(r), r.rates.host_delay_ticks)
    row = sim.state()
    return r, interp, row, StateView(row)


# ---- the swap: the host's end (ConstraintSwaps) and the live view's (LiveFeed)


class _BrokenVolume:
    def query(self, x, y, z):
        raise RuntimeError("look-up table corrupt")


def _swaps(r, interp):
    return ConstraintSwaps.for_run(r, interp.constraint)


def test_the_host_builds_checks_and_swaps_a_drawing_in_between_two_cycles(parts):
    r, interp, _row, state = parts
    swaps = _swaps(r, interp)
    before = interp.constraint
    cx, cy = r.constraint["centre_m"]
    x = interp.arm.forward(state.q)
    swaps.take(7, np.array(_hexagon(cx, cy, 0.016)), interp.constraint, interp.arm, x)
    assert swaps.pending is not None and interp.constraint is before, "built now, swapped in at the next cycle"
    swaps.swap_pending(interp, state)
    assert swaps.answer == (7, RESULT["IN_FORCE"]) and interp.constraint is not before
    assert swaps.swaps == 1 and swaps.history[0][0] == state.time_s and swaps.pending is None


def test_the_host_refuses_a_drawing_it_cannot_build_whatever_the_live_view_checked(parts):
    r, interp, _row, state = parts
    swaps = _swaps(r, interp)
    before = interp.constraint
    cx, cy = r.constraint["centre_m"]
    x = interp.arm.forward(state.q)
    for seq, points in ((1, [[cx + 0.2, cy]] * 6), (2, _hexagon(cx + 0.02, cy, 0.016)), (3, [[math.nan, 0.0]] * 5), (4, np.zeros((0, 2)))):
        swaps.take(seq, np.array(points), interp.constraint, interp.arm, x)
        assert swaps.answer == (seq, RESULT["REFUSED_CURVE"]) and swaps.pending is None, points
    swaps.swap_pending(interp, state)
    assert interp.constraint is before and not swaps.history


def test_a_swap_whose_check_raises_is_refused_and_answered(parts):
    r, interp, _row, state = parts
    swaps = _swaps(r, interp)
    before = interp.constraint
    swaps.pending = (5, [[0.0, 0.0]] * 4, _BrokenVolume())
    swaps.swap_pending(interp, state)  # the host loop's call: it must not raise
    assert swaps.answer == (5, RESULT["REFUSED_CUTTER"])
    assert interp.constraint is before and swaps.pending is None and not swaps.history


def _server(r, interp, row, feed):
    feed.after_cycle(row, 1, 0.02, 0.0)
    return LiveServer(feed, r, "lvfeedtest", "tok", 0, interp.arm)


class _HostAnswersAtTheLastMoment(LiveFeed):
    """The pump sends the drawing and the host's answer comes just as the server gives up."""

    def withdraw(self, req):
        taken = self.take_pending()
        if taken is not None:
            self.answer(taken, 1.25)
        return super().withdraw(req)


def test_a_swap_taken_as_the_server_gives_up_is_reported_as_done(parts, monkeypatch):
    r, interp, row, _state = parts
    monkeypatch.setattr(server_mod, "SWAP_WAIT_S", 0.05)
    feed = _HostAnswersAtTheLastMoment(interp.constraint)
    server = _server(r, interp, row, feed)
    try:
        cx, cy = r.constraint["centre_m"]
        code, reply = server.set_constraint({"points_m": _hexagon(cx, cy, 0.016)})
    finally:
        server.httpd.server_close()
    assert code == 200, reply
    assert feed.constraint_version == 1 and feed.constraint is feed.history[0][2] and feed.history[0][0] == 1.25


def test_a_swap_no_host_takes_is_withdrawn(parts, monkeypatch):
    r, interp, row, _state = parts
    monkeypatch.setattr(server_mod, "SWAP_WAIT_S", 0.05)
    feed = LiveFeed(interp.constraint)
    before = feed.constraint
    server = _server(r, interp, row, feed)
    try:
        cx, cy = r.constraint["centre_m"]
        code, reply = server.set_constraint({"points_m": _hexagon(cx, cy, 0.016)})
    finally:
        server.httpd.server_close()
    assert code == 503 and "not applied" in reply["error"]
    assert feed.pending is None and feed.take_pending() is None, "nothing is left for the pump to send"
    assert feed.constraint is before and feed.constraint_version == 0


# ---- the drawn boundary and the position monitor


def test_a_drawn_boundary_stays_the_monitor_margin_inside_the_monitor_region(default_resolved):
    current, arm = build_constraint(default_resolved), build_arm(default_resolved)
    region = msgspec.to_builtins(default_resolved.target.monitor.region)
    margin = monitor_margin_m(default_resolved, current)
    assert margin == pytest.approx(3e-3)  # safety.monitor_margin_mm's default
    cx, cy = region["centre_m"]
    # Control points 27 mm out: the curve reaches 22.5 mm, inside the monitor's 23 mm region
    # but within its 3 mm margin, where zone III would begin as the monitor trips.
    wide = parse_points(_hexagon(cx, cy, 0.027))
    with pytest.raises(DrawError, match="margin"):
        build_drawn(wide, current, region, arm, (cx, cy, 0.0), margin_m=margin)
    v = build_drawn(parse_points(_hexagon(cx, cy, 0.022)), current, region, arm, (cx, cy, 0.0), margin_m=margin)
    outer = v.slices[0][1].outer_curve
    assert np.max(np.hypot(outer[:, 0] - cx, outer[:, 1] - cy)) <= region["radius_m"] - margin


# ---- the cut region


def test_the_cut_region_keeps_a_point_every_step_of_travel_at_any_speed():
    cut = CutRegion()
    # 5 mm between two host cycles (1 m/s at Ts1 = 5 ms), spindle on, then off, then on elsewhere.
    xs = [0.10 + 5e-3 * i for i in range(10)]
    cut.add_samples([(x, 0.15, 0.0) for x in xs], [True] * 10)
    assert len(cut) == round(45e-3 / CUT_STEP_M) + 1
    p = np.array(cut.points)
    assert np.allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), CUT_STEP_M, atol=2e-6)
    n = len(cut)
    cut.add_samples([(0.20, 0.15, 0.0), (0.21, 0.15, 0.0)], [False, False])
    assert len(cut) == n  # the spindle off: nothing cut
    # A curve: a quarter circle of 20 mm radius in 2 mm chords; points 0.25 mm apart along them.
    arc = [(0.13 + 0.02 * math.cos(a), 0.157 + 0.02 * math.sin(a), -0.01) for a in np.linspace(0, math.pi / 2, 17)]
    cut.add_samples(arc, [True] * len(arc))
    q = np.array(cut.points[n:])
    assert q[0] == pytest.approx(arc[0], abs=1e-6)
    chords = sum(math.dist(a, b) for a, b in itertools.pairwise(arc))
    assert abs(len(q) - (chords / CUT_STEP_M + 1)) <= 1
    assert np.all(np.linalg.norm(np.diff(q, axis=0), axis=1) <= CUT_STEP_M + 2e-6)


def test_the_cut_region_is_served_from_its_encoding_made_as_it_grew(monkeypatch):
    cut = CutRegion()
    step = 40 * CUT_STEP_M  # 40 points per sample
    samples = [(1e-3 * (i % 2), i * step, 0.0) for i in range(CUT_MAX_POINTS // 40 + 10)]
    cut.add_samples(samples, [True] * len(samples))
    assert len(cut) == CUT_MAX_POINTS  # the cap
    assert len(cut.blocks) == CUT_MAX_POINTS // CUT_BLOCK

    def no_encoding(*a, **k):
        raise AssertionError("the cut region was encoded again for a request")

    monkeypatch.setattr(frames_mod.json, "dumps", no_encoding)
    for start in (0, 1, CUT_BLOCK, 12_345, CUT_MAX_POINTS - 1, CUT_MAX_POINTS):
        parts = cut.body(start)
        reply = json.loads(b"".join(parts))
        assert reply["from"] == start and reply["count"] == CUT_MAX_POINTS - start
        assert reply["cut"] == cut.points[start:]
        # The whole blocks are the ones made as the region grew; what is joined per request
        # is at most the blocks' two ragged ends.
        made = {id(b) for b in cut.blocks}
        loose = [p for p in parts if id(p) not in made]
        assert sum(p.count(b"[") for p in loose) <= 2 * CUT_BLOCK + 1
    with pytest.raises(ValueError):
        cut.body(CUT_MAX_POINTS + 1)


# ---- the summary's figures per constraint


def test_the_summary_figures_measure_each_tick_against_the_constraint_then_in_force(default_resolved):
    r = default_resolved
    first, arm = build_constraint(r), build_arm(r)
    cx, cy = r.constraint["centre_m"]
    drawn = build_drawn(parse_points(_hexagon(cx, cy, 0.012)), first, msgspec.to_builtins(r.target.monitor.region), arm, (cx, cy, 0.0), margin_m=3e-3)
    # 100 ticks 5 mm from the centre (zone I of the first constraint, II of the drawn one), then
    # 100 at 12 mm (zone II of the first, III of the drawn); the swap is between them.
    n = 200
    tel = np.zeros((n, len(STATE_COLUMNS)))
    tel[:, COL["time_s"]] = np.arange(n) * 1e-3
    tel[:, COL["flags"]] = STATE["SERVO_ON"]
    for i in range(n):
        tel[i, COL["q0"] : COL["q0"] + 3] = arm.inverse((cx + (0.005 if i < 100 else 0.012), cy, 0.0))
    tel[:, COL["dq0"]] = 0.1
    feed = LiveFeed(first)
    feed.history.append((0.1, [], drawn))  # swapped in at t = 0.1 s: ticks 100..199
    xyz = arm.forward_many(tel[:, COL["q0"] : COL["q0"] + 3])
    z_first, z_drawn = first.zones_many(xyz[:100]), drawn.zones_many(xyz[100:])
    assert set(z_first) == {1} and set(z_drawn) == {3}
    assert set(drawn.zones_many(xyz[:100])) == {2}  # measured against the last constraint alone, no tick is in zone I
    r = replace(r, rates=replace(r.rates, ts2_s=1e-3))
    f = summarize("run", r, tel, np.zeros((0, len(HOST_COLUMNS))), first, arm, swaps=[(t, c) for t, _, c in feed.history])
    assert f["time_in_zone_s"]["zone1"] == pytest.approx(0.1) and f["time_in_zone_s"]["zone3"] == pytest.approx(0.1)
    speed = np.linalg.norm(arm.velocity_many(tel[:, COL["q0"] : COL["q0"] + 3], tel[:, COL["dq0"] : COL["dq0"] + 3]), axis=1)
    assert f["mean_free_zone_speed_mm_s"] == pytest.approx(float(np.mean(speed[:100])) * 1e3, abs=5e-4)  # 3 decimals
    assert f["max_penetration_mm"] == pytest.approx(float(np.max(drawn.penetration_many(xyz[100:]))) * 1e3, abs=5e-5)  # 4 decimals


# ---- the host


def test_the_live_view_refuses_an_empty_token_with_exit_code_7(default_resolved, tmp_path, monkeypatch, capsys):
    from knee_ctl.processes import live

    config = tmp_path / "scenario.json"
    write_resolved(config, default_resolved)
    monkeypatch.setattr(live.Stop, "install", classmethod(lambda cls: None))
    monkeypatch.setenv("KNEE_LIVE_TOKEN", "")
    code = live.main(["--config", str(config), "--prefix", "lvnotoken", "--port", "0"])
    out = capsys.readouterr().out
    assert code == 7, out
    assert "KNEE_LIVE_TOKEN" in json.loads(out.strip().splitlines()[-1])["error"]
