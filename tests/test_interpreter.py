"""The interpreter's rules: gains over the zones (Fig. 5.7), desired positions (5.2.1), re-arm."""

import math

import numpy as np
import pytest

from knee_ctl import _native
from knee_ctl.control.build import build_interpreter
from knee_ctl.wire.messages import CMD, COL, COMMAND_FIELDS, STATE_COLUMNS, HandpieceView, StateView


def state_at(interp, x, y, z=0.0, dq=(0.0, 0.0, 0.0), safe_cause=None, tick=100):
    row = np.zeros(len(STATE_COLUMNS))
    q = interp.arm.inverse((x, y, z), elbow=1.0)
    row[COL["q0"] : COL["q0"] + 3] = q
    row[COL["dq0"] : COL["dq0"] + 3] = dq
    row[COL["tick"]] = tick
    row[COL["layout_version"]] = _native.LAYOUT_VERSION
    if safe_cause is not None:
        row[COL["flags"]] = _native.STATE_FLAGS["SAFE"]
        row[COL["safe_cause"]] = _native.SAFE_CAUSES.index(safe_cause)
    return StateView(row)


def at_radius(interp, r_mm, angle_deg=30.0):
    cx, cy = interp.constraint.centre
    a = math.radians(angle_deg)
    return cx + r_mm * 1e-3 * math.cos(a), cy + r_mm * 1e-3 * math.sin(a)


def test_gains_rise_through_zone_two_and_are_higher_going_out(default_resolved):
    interp = build_interpreter(default_resolved)
    s = default_resolved.strategy
    kp = lambda c: np.diag(c.kp)  # noqa: E731
    free = interp.update(state_at(interp, *at_radius(interp, 2.0)), 0.0)
    assert kp(free) == pytest.approx(s.kp_free)
    assert np.diag(free.kd) == pytest.approx(s.kd_free)
    # Moving outward at 15 mm (half-way through zone II) vs moving inward.
    x, y = at_radius(interp, 15.0)
    j = interp.arm.jacobian(interp.arm.inverse((x, y, 0.0)))
    out_dir = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    dq_out = np.linalg.solve(j, 0.01 * out_dir)
    going_out = interp.update(state_at(interp, x, y, dq=dq_out), 0.0)
    coming_in = interp.update(state_at(interp, x, y, dq=-dq_out), 0.0)
    half = np.array(s.kp_free) + 0.5 * (np.array(s.kp_boundary) - np.array(s.kp_free))
    assert kp(going_out) == pytest.approx(half, rel=1e-3)
    assert np.all(kp(coming_in)[:2] < kp(going_out)[:2])
    beyond = interp.update(state_at(interp, *at_radius(interp, 21.0)), 0.0)
    assert kp(beyond) == pytest.approx(s.kp_boundary)


def test_desired_position_rules(default_resolved):
    interp = build_interpreter(default_resolved)
    # Zone I/II: the current position (the robot stays where the hand leaves it).
    st = state_at(interp, *at_radius(interp, 12.0))
    assert interp.update(st, 0.0).q_d == pytest.approx(st.q)
    # Zone III: the boundary point, so the law pulls the cutter back.
    st = state_at(interp, *at_radius(interp, 22.0, angle_deg=-60))
    cmd = interp.update(st, 0.0)
    xd = interp.arm.forward(cmd.q_d)
    assert xd[:2] == pytest.approx(at_radius(interp, 20.0, angle_deg=-60), abs=2e-6)
    # Within Δr of the boundary: snapped onto it.
    st = state_at(interp, *at_radius(interp, 19.9, angle_deg=100))
    xd = interp.arm.forward(interp.update(st, 0.0).q_d)
    assert xd[:2] == pytest.approx(at_radius(interp, 20.0, angle_deg=100), abs=2e-6)


def test_rearm_after_a_watchdog_trip_without_a_jump(default_resolved):
    interp = build_interpreter(default_resolved)
    st = state_at(interp, *at_radius(interp, 22.0), safe_cause="watchdog")
    cmd = interp.update(st, 0.0)
    assert cmd.flags & CMD["REARM"]
    assert cmd.q_d == pytest.approx(st.q), "resume where the robot is"
    st = state_at(interp, *at_radius(interp, 5.0), safe_cause="host_fault")
    assert not interp.update(st, 0.0).flags & CMD["REARM"], "a fault needs a person, not an automatic re-arm"


def _handpiece(held: bool, alive: bool = True) -> HandpieceView:
    f = _native.HANDPIECE_FLAGS
    flags = (f["DEADMAN_HELD"] if held else 0) | ((f["HANDLE_ALIVE"] | f["ESTOP_ALIVE"] | f["SPINDLE_ALIVE"]) if alive else 0)
    return HandpieceView.from_tuple((1, 0.0, flags, 0.0, 0.0, 0))


@pytest.mark.parametrize("cause", [c for c in _native.SAFE_CAUSES if c != "none"])
def test_each_safe_cause_is_re_armed_by_the_documented_rule(default_resolved, cause):
    """docs/safety.md: start-up, the watchdog and a released dead-man re-arm by themselves once
    the handpiece allows motion; a fault of the handpiece (its service quiet, a heartbeat lost)
    only after the dead-man is released and pressed again; every other cause never."""
    interp = build_interpreter(default_resolved)
    st = state_at(interp, *at_radius(interp, 5.0), safe_cause=cause)

    def rearms(handpiece: HandpieceView) -> bool:
        return bool(interp.update(st, 0.0, handpiece).flags & CMD["REARM"])

    held_first = rearms(_handpiece(held=True))
    if cause in ("startup", "watchdog", "deadman"):
        assert held_first, f"{cause}: re-armed once the handpiece allows motion"
        return
    assert not held_first, f"{cause}: no re-arm by itself"
    assert not rearms(_handpiece(held=False, alive=False)), f"{cause}: a release on a dead handle is no release"
    assert not rearms(_handpiece(held=True)), f"{cause}: still held, never released"
    assert not rearms(_handpiece(held=False)), f"{cause}: released: the handpiece does not allow motion"
    again = rearms(_handpiece(held=True))
    if cause in ("handpiece", "heartbeat"):
        assert again, f"{cause}: re-armed on the new press"
    else:
        assert not again, f"{cause}: latched for the run"


def test_sequence_numbers_move_forward_and_the_vector_matches_the_layout(default_resolved):
    interp = build_interpreter(default_resolved)
    st = state_at(interp, *at_radius(interp, 5.0))
    a, b = interp.update(st, 0.0), interp.update(st, 0.0)
    assert b.seq == a.seq + 1
    v = b.to_vector()
    assert len(v) == len(COMMAND_FIELDS)
    assert v[COMMAND_FIELDS.index("kp11")] == b.kp[1, 1]
    assert v[COMMAND_FIELDS.index("watchdog_s")] == pytest.approx(0.03)
