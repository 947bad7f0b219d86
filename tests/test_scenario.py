"""Scenario files are validated at the edge: every bad field is refused by name."""

import math
import re
from pathlib import Path

import pytest

from knee_ctl.config import scenario
from knee_ctl.config.scenario import ScenarioError, default_scenario_text


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def edit(old: str, new: str) -> str:
    text = default_scenario_text()
    assert old in text
    return text.replace(old, new)


def test_the_default_resolves_to_the_thesis_setup(default_resolved):
    r = default_resolved
    assert r.rates.ticks_per_host == 8
    assert r.rates.ts1_s == pytest.approx(0.005)
    c = r.constraint
    assert c["circle_radius_m"] == pytest.approx(0.020)
    assert c["zone2_width_m"] == pytest.approx(0.010)
    assert c["centre_m"] == pytest.approx([0.13, 0.157])


def test_a_host_period_that_is_not_a_whole_number_of_ticks_is_kept_on_the_target_clock():
    """Fig. 6.10's Ts1 = 5 ms over Ts2 = 2 ms: ⌊Ts1/Ts2⌋ = 2 ticks, the target keeps Ts1 itself."""
    import tomllib

    data = tomllib.loads(default_scenario_text())
    data["rates"]["ts2_us"] = 2000.0
    data.setdefault("target", {}).update(velocity_window_us=2000.0, velocity_filter_hz=100.0, compute_delay_ticks=0.5)
    r = scenario.resolve(data, Path("."))
    assert (r.rates.ticks_per_host, r.rates.ts1_s, r.rates.whole_ticks) == (2, pytest.approx(5e-3), False)
    assert r.target.ts1_s == pytest.approx(5e-3) and r.target.compute_delay_ticks == 0.5
    whole = scenario.resolve(tomllib.loads(default_scenario_text()), Path("."))
    assert whole.target.ts1_s is None and whole.rates.whole_ticks and whole.target.compute_delay_ticks == 0.0


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("radius_mm = 20.0", "radius_mm = nan", "constraint.radius_mm"),
        ("ts2_us = 625.0", "ts2_us = 5000.0", "not shorter than Ts1"),
        ("kp_free = [0.0, 0.0, 0.0]", "kp_fre = [0.0, 0.0, 0.0]", "kp_fre"),
        ('name = "implicit-joint"', 'name = "telepathy"', "strategy.name"),
        ('units = "si"', 'units = "furlongs"', "strategy.units"),
        ("force_n = 10.0", "force_n = inf", "hand.force_n"),
        ("zone2_width_mm = 10.0", "zone2_width_mm = 25.0", "zone II"),
        ('centre_mm = "start"', "centre_mm = [400.0, 0.0]", "reach"),
        ("kd_boundary = [13.5, 10.8, 500.0]", "kd_boundary = [13.5, 10.8]", "list of 3 numbers"),
        ('gain_bounds = "warn"', 'gain_bounds = "refuse"\nkd_free = 1', "[safety] has unknown field(s) kd_free"),
        ("kp_boundary = [1350.0, 1350.0, 40000.0]", "kp_boundary = [1350.0, 9000.0, 40000.0]", "strategy.kp_boundary[1]"),
        ("watchdog_ms = 30.0", "watchdog_ms = 0.1", "target.watchdog_ms"),
        ("effort_limit = [8.0, 8.0, 60.0]", "effort_limit = [8.0, 80.0, 60.0]", "target.effort_limit[1]"),
    ],
)
def test_bad_fields_are_named(tmp_path, old, new, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        scenario.load(write(tmp_path, edit(old, new)))


def test_bad_files_get_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot be read"):
        scenario.load(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        scenario.load(write(tmp_path, default_scenario_text()[:200] + "\n[[[["))
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError, match="UTF-8"):
        scenario.load(p)


def test_a_bad_rig_file_is_named(tmp_path):
    rig = tmp_path / "rig.toml"
    from knee_ctl import _native

    rig.write_text(_native.default_rig_toml().replace("l2_m = 0.157", "l2_m = -0.157"))
    with pytest.raises(ScenarioError, match=re.escape("arm.l2_m")):
        scenario.load(write(tmp_path, edit('file = "thesis"', f'file = "{rig}"')))


def test_controller_units_convert_at_the_edge(tmp_path):
    text = (
        edit('units = "si"', 'units = "controller"')
        .replace("kp_boundary = [1350.0, 1350.0, 40000.0]", "kp_boundary = [10000.0, 10000.0, 40000.0]")
        .replace("kd_boundary = [13.5, 10.8, 500.0]", "kd_boundary = [80.0, 80.0, 400.0]")
    )
    r = scenario.load(write(tmp_path, text))
    # 0.135 N·m per controller unit (eq. 4.71): K_p 10000 → 1350 N·m/rad, K_d 80 → 10.8 N·m·s/rad.
    assert r.strategy.kp_boundary[:2] == pytest.approx([1350.0, 1350.0])
    assert r.strategy.kd_boundary[:2] == pytest.approx([10.8, 10.8])
    assert r.strategy.kp_boundary[2] == pytest.approx(40000.0 * 1.0)


def test_a_polygon_constraint_from_points(tmp_path):
    text = (
        edit('type = "circle"', 'type = "points"')
        .replace("radius_mm = 20.0", "points_mm = [[-20, -15], [20, -15], [25, 0], [20, 15], [-20, 15], [-25, 0]]")
        .replace("zone2_width_mm = 10.0", "zone2_width_mm = 5.0")
        .replace("# centre_mm and boundary_radius_mm default to the circle's", "boundary_radius_mm = 15.0")
    )
    r = scenario.load(write(tmp_path, text))
    assert r.constraint["circle_radius_m"] is None
    assert len(r.constraint["points_m"]) == 6
    assert not math.isnan(r.hand.boundary_radius_m)


def test_gains_outside_eqs_4_50_and_4_51_warn_or_refuse(tmp_path):
    # 7.3.1's K_d = 80 units (10.8 N·m·s/rad) is underdamped for joint 1 at θ2 = 90° (M = 0.032 kg·m²).
    thesis = edit("kd_boundary = [13.5, 10.8, 500.0]", "kd_boundary = [10.8, 10.8, 500.0]")
    r = scenario.load(write(tmp_path, thesis))
    assert len(r.warnings) == 1 and "kd_boundary[0]" in r.warnings[0] and "4.50" in r.warnings[0]
    with pytest.raises(ScenarioError, match=re.escape("eq. 4.50")):
        scenario.load(write(tmp_path, thesis.replace('gain_bounds = "warn"', 'gain_bounds = "refuse"')))
    assert scenario.load(write(tmp_path, thesis.replace('gain_bounds = "warn"', 'gain_bounds = "ignore"'))).warnings == ()
    stiff = edit("resonance_hz = 120.0", "resonance_hz = 40.0")
    with pytest.raises(ScenarioError, match=re.escape("eq. 4.51")):
        scenario.load(write(tmp_path, stiff.replace('gain_bounds = "warn"', 'gain_bounds = "refuse"')))


def test_equal_rates_are_for_the_lockstep_study_only(tmp_path):
    """Fig. 6.11's Ts2 = Ts1 needs `rates.allow_equal_rates`; the real-time launcher refuses it."""
    from knee_ctl.processes.launcher import run

    equal = (
        edit("ts2_us = 625.0", "ts2_us = 5000.0\nallow_equal_rates = true")
        .replace("velocity_filter_hz = 150.0", "velocity_filter_hz = 80.0")
        .replace("velocity_window_us = 625.0", "velocity_window_us = 5000.0")
    )
    resolved = scenario.load(write(tmp_path, equal))
    assert resolved.rates.ticks_per_host == 1 and resolved.rates.lockstep_only
    with pytest.raises(ScenarioError, match=re.escape("lockstep study of Fig. 6.11")):
        run(resolved, 1.0, tmp_path / "run")
    assert not (tmp_path / "run").exists(), "refused before anything started"
    with pytest.raises(ScenarioError, match=re.escape("rates.allow_equal_rates: only for Ts2 = Ts1")):
        scenario.load(write(tmp_path, edit("ts2_us = 625.0", "ts2_us = 625.0\nallow_equal_rates = true")))


@pytest.mark.parametrize("name", ["damping", "damping-decoupled"])
def test_a_force_filter_whose_saturation_is_below_its_dead_zone_is_refused(tmp_path, name):
    """Fig. 7.20: saturation below the dead zone would turn the hand's push into a command
    against it."""
    text = edit('name = "implicit-joint"', f'name = "{name}"\nforce_dead_zone = 2.0\nforce_saturation = 0.1')
    with pytest.raises(ScenarioError, match=re.escape("strategy.force_saturation: must be above strategy.force_dead_zone")):
        scenario.load(write(tmp_path, text))


def test_the_live_views_spring_hand_stays_below_the_force_trip(tmp_path):
    resolved = scenario.load(write(tmp_path, edit("force_limit_n = 25.0", "force_limit_n = 10.0")))
    live, note = scenario.with_spring_hand(resolved)
    assert live.hand.model == "spring" and live.hand.force_limit_n == pytest.approx(8.0)
    assert "below safety.force_limit_n" in note


def test_a_constraint_that_leaves_the_start_in_zone_iii_is_refused(tmp_path):
    text = edit('centre_mm = "start"', "centre_mm = [160.0, 157.0]")  # the 20 mm circle 30 mm away
    with pytest.raises(ScenarioError, match=r"constraint: the cutter's start \(130.0, 157.0, 0.0\) mm is in zone III"):
        scenario.load(write(tmp_path, text))
