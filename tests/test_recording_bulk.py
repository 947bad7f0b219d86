"""The recording's messages encoded in bulk (``_native.json_rows``) read back as the Python
encoder's: the same keys in the same order and the same values, every float exactly."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.recording import channels as ch
from knee_ctl.wire.messages import COL, COMMAND_FIELDS, STATE_COLUMNS

_decode = msgspec.json.decode
_floats = st.floats(-1e12, 1e12, width=64) | st.floats(-1e-6, 1e-6, width=64)  # every magnitude a sample holds
_ints = st.integers(-(2**40), 2**40).map(float)
_INT_COLS = {
    COL[c]
    for c in ("tick", "flags", "safe_cause", "last_rejection", "cmd_seq", "cmd_state_tick", "cmd_accepted_tick", "commands_accepted", "commands_rejected", "safe_entries", "overruns", "layout_version")
}
_INT_COLS |= {COL[f"{s}{i}"] for s in ("counts", "adc", "dac") for i in range(3)}


@st.composite
def _state_rows(draw: st.DrawFn) -> np.ndarray:
    n = draw(st.integers(1, 6))
    rows = draw(arrays(np.float64, (n, len(STATE_COLUMNS)), elements=_floats))
    for c in _INT_COLS:  # the integer columns hold integers (names past their list too)
        rows[:, c] = [draw(st.integers(-3, 2**31)) for _ in range(n)]
    return rows


def _same(a: list[bytes], b: list[bytes]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        dx, dy = _decode(x), _decode(y)
        assert list(dx) == list(dy), "the keys in the schema's order"
        assert dx == dy


@settings(max_examples=60, deadline=None)
@given(_state_rows(), st.booleans())
def test_state_messages_in_bulk_read_back_as_the_python_encoders(rows, with_arm):
    arm = Arm(0.3, 0.25) if with_arm else None
    _same(ch.state_messages(rows, arm), ch._state_messages_python(rows, arm))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5).flatmap(lambda n: arrays(np.float64, (n, len(COMMAND_FIELDS)), elements=_ints)), st.data())
def test_command_messages_in_bulk_read_back_as_one_by_one(vectors, data):
    ints = {ch._CMD[k] for k in ("seq", "state_tick", "flags", "fault_code")}
    for c in range(vectors.shape[1]):
        if c not in ints:
            vectors[:, c] = data.draw(arrays(np.float64, len(vectors), elements=_floats))
    _same(ch.command_messages(vectors), [ch.command_message(v) for v in vectors])


def test_a_non_finite_row_is_refused_or_written_as_null():
    rows = np.zeros((2, len(STATE_COLUMNS)))
    rows[1, COL["period_s"]] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        ch.state_messages(rows, None)
    assert _decode(ch.state_messages(rows, None, nulls=True)[1])["period_s"] is None
    with pytest.raises(ValueError, match="non-finite"):
        ch.command_messages(np.full((1, len(COMMAND_FIELDS)), np.inf))


def test_a_bad_field_is_named():
    with pytest.raises(ValueError, match='"x": column 9 past the table'):
        _native.json_rows(np.zeros((1, 3)), [ch.field("x", "int", [9])])


_counts = st.integers(0, 2**40)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), _counts, _counts, _floats, _floats, _floats, _counts, st.booleans()), min_size=1, max_size=5))
def test_cycle_messages_in_bulk_read_back_as_one_by_one(cycles):
    _same(ch.cycle_messages(np.array(cycles, dtype=float)), [ch.cycle_message(*c) for c in cycles])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_counts, _floats, st.integers(0, 2**16 - 1), _floats, _floats, _counts), min_size=1, max_size=5))
def test_handpiece_messages_in_bulk_read_back_as_one_by_one(samples):
    _same(ch.handpiece_messages(np.array(samples, dtype=float)), [ch.handpiece_message(*h) for h in samples])


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5).flatmap(lambda n: arrays(np.float64, (n, 7), elements=_floats)))
def test_cutting_messages_in_bulk_read_back_as_one_by_one(rows):
    _same(ch.cutting_messages(rows), [ch.cutting_message(tuple(r)) for r in rows])
