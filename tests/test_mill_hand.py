"""The milling hand's [hand] table: resolved to the rig's SI fields, every bad field refused in
one line naming it and the fix."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import pytest

from knee_ctl.config import resolved as r
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.load import resolve

SCENARIO = Path(str(resources.files("knee_ctl").joinpath("scenarios/cut_circle.toml")))


def _data(**hand) -> dict:
    data = tomllib.loads(SCENARIO.read_text())
    data["hand"] = {**data["hand"], **hand}
    return data


def test_the_milling_hand_resolves_in_si_relative_to_the_start():
    res = resolve(_data(), SCENARIO.parent)
    h = res.hand
    assert isinstance(h, r.MillHandConfig)
    # The region about the constraint's centre (the start), its top relative to the start height.
    assert h.centre_m == pytest.approx((0.13, 0.157)) and h.half_size_m == pytest.approx((0.02, 0.02))
    assert h.top_m == pytest.approx(-0.0005) and h.depth_m == pytest.approx(0.002) and h.step_over_m == pytest.approx(0.0038)
    assert h.feed_m_per_s == pytest.approx(0.008) and h.round and h.bottom_half_size_m is None


@pytest.mark.parametrize(
    ("hand", "starts"),
    [
        ({"step_over_mm": 5.0}, "hand.step_over_mm = 5: must be under the cutter's diameter (cutting.cutter.diameter_mm = 5)"),
        ({"lag_mm": 1.0}, "hand.lag_mm = 1: must exceed hand.margin_mm = 1"),
        ({"layer_mm": 3.0}, "hand.layer_mm"),
        ({"feed_mm_s": 30.0}, "hand.feed_mm_s"),
        ({"half_size_mm": [0.0, 20.0]}, "hand.half_size_mm"),
        ({"lag": 1.0}, "hand"),
    ],
)
def test_bad_milling_hands_are_refused_in_one_line_naming_the_field(hand, starts):
    with pytest.raises(ScenarioError) as e:
        resolve(_data(**hand), SCENARIO.parent)
    msg = str(e.value)
    assert "\n" not in msg and starts in msg, msg


def test_the_rig_reads_the_milling_hand_the_host_sends():
    """The hand's JSON is the rig's MillConfig (unknown fields refused there): a lockstep made from it runs."""
    from knee_ctl import _native
    from knee_ctl.config.scenario import native_world

    res = resolve(_data(), SCENARIO.parent)
    sim = _native.Lockstep(native_world(res), 1)
    assert sim is not None
    with pytest.raises(Exception, match="unknown field"):
        _native.Lockstep(native_world(res).replace('"lag_m"', '"lag_mm"'), 1)
