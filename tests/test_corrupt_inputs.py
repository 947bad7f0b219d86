"""Corrupt inputs: each gives a one-line error naming the problem and exit code 2, no traceback."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from knee_ctl.config import scenario
from knee_ctl.config.scenario import ScenarioError, default_scenario_text

DEFAULT = default_scenario_text()


def _cli(tmp_path, content: bytes) -> subprocess.CompletedProcess:
    p = tmp_path / "s.toml"
    p.write_bytes(content)
    return subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "sim", "--scenario", str(p), "--out", str(tmp_path / "o"), "--duration", "0.1"], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    "content",
    [
        DEFAULT[: DEFAULT.index("kd_boundary") + len("kd_bounda")].encode(),  # truncated mid-key
        b"\x00\xff\xfe random bytes \x13\x37",
        DEFAULT.replace("radius_mm = 20.0", 'radius_mm = "twenty"').encode(),  # wrong type
        DEFAULT.replace("[strategy]", "[strategy\n").encode(),  # malformed
        DEFAULT.replace("kp_free = [0.0, 0.0, 0.0]", "kp_free = 7").encode(),
        DEFAULT.replace('type = "circle"', 'type = "points"').replace("radius_mm = 20.0", "points_mm = [[0, 0], [1, 1], [2, 0]]").encode(),
        DEFAULT.replace("deadman = [[0.0, true]]", "deadman = [[2.0, true], [1.0, false]]").encode(),
        DEFAULT.replace('can = "virtual"', 'can = "warp:drive"').encode(),
    ],
    ids=["truncated", "random-bytes", "wrong-type", "malformed", "scalar-for-list", "three-points", "script-order", "bad-can"],
)
def test_corrupt_scenarios_fail_in_one_line(tmp_path, content):
    proc = _cli(tmp_path, content)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) <= 2 and lines[0].startswith("scenario error"), proc.stderr


_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12,
)
_base = tomllib.loads(DEFAULT)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(_base)), st.data())
def test_random_scenarios_never_crash_the_loader(section, data):
    """Any value anywhere: the loader either accepts the scenario or raises ScenarioError."""
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in _base.items()}
    if isinstance(doc[section], dict) and doc[section] and data.draw(st.booleans()):
        key = data.draw(st.sampled_from(sorted(doc[section])))
        doc[section][key] = data.draw(_values)
    else:
        doc[section] = data.draw(_values)
    with contextlib.suppress(ScenarioError):
        scenario.resolve(doc, __import__("pathlib").Path.cwd())
