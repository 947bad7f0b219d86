"""Scenario [constraint] types beyond the circle: each resolves to its SI description, rebuilds
to the same object, places the position monitor about itself, and refuses bad fields by name."""

import re
from importlib import resources
from pathlib import Path

import pytest

from knee_ctl.config import scenario
from knee_ctl.config.scenario import ScenarioError, build_constraint, default_scenario_text
from knee_ctl.constraint import ClosedVolume, Placed, SolidConstraint, Trajectory
from knee_ctl.control.build import build_interpreter
from test_interpreter import state_at

START = (0.13, 0.157)


def with_constraint(tmp_path: Path, body: str, hand: str = "boundary_radius_mm = 15.0") -> Path:
    text = default_scenario_text()
    a, b = text.index("[constraint]"), text.index("[strategy]")
    text = text[:a] + "[constraint]\n" + body.strip() + "\n\n" + text[b:]
    text = text.replace("# centre_mm and boundary_radius_mm default to the circle's", hand)
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def load(tmp_path, body, **kw):
    return scenario.load(with_constraint(tmp_path, body, **kw))


@pytest.mark.parametrize("name", ["trajectory", "dome", "kidney", "plateau"])
def test_the_shipped_examples_resolve(name):
    path = resources.files("knee_ctl").joinpath(f"scenarios/{name}.toml")
    r = scenario.load(Path(str(path)))
    c = build_constraint(r)
    region = r.target.monitor.region
    own = c.monitor_region()
    assert region.radius_m == pytest.approx(own["radius_m"] + 0.003)
    assert region.z_min_m == pytest.approx(own["z_min_m"] - 0.003)
    # The cutter starts inside the constraint, out of zone III.
    q = c.query(*START, own["z_min_m"] + 0.5 * (own["z_max_m"] - own["z_min_m"]) if name != "dome" else 0.0)
    assert q.zone in (1, 2)


def test_the_kidney_example_has_multi_intersection_rows():
    path = resources.files("knee_ctl").joinpath("scenarios/kidney.toml")
    c = build_constraint(scenario.load(Path(str(path))))
    assert isinstance(c, ClosedVolume) and c.multi
    assert max(len(r) for r, _ in c.slices[0][1].multi) == 3


def test_a_trajectory_in_the_scenario(tmp_path):
    r = load(
        tmp_path,
        """
type = "trajectory"
points_mm = [[-20.0, 0.0], [20.0, 0.0]]
width_mm = 4.0
length_limit_mm = 30.0
zone2_width_mm = 1.5
""",
    )
    c = r.constraint
    assert (c["type"], c["width_m"], c["length_limit_m"], c["smooth"]) == ("trajectory", 0.004, pytest.approx(0.03), True)
    built = build_constraint(r)
    assert isinstance(built, Placed) and isinstance(built.inner, Trajectory)
    q = built.query(START[0] + 0.02, START[1] + 0.001, 0.0)  # past the cut end (10 mm from the start)
    assert q.zone == 3 and q.desired_point[:2] == pytest.approx((START[0] + 0.01, START[1]), abs=1e-9)


def test_the_interpreter_aims_at_the_trajectory_and_the_point(tmp_path):
    r = load(
        tmp_path,
        """
type = "trajectory"
points_mm = [[-20.0, 0.0], [20.0, 0.0]]
width_mm = 4.0
zone2_width_mm = 1.5
""",
    )
    interp = build_interpreter(r)
    z = interp.arm.forward(state_at(interp, *START).q)[2]
    for x, y, aim in [(5.0, 1.0, (5.0, 0.0)), (25.0, 0.5, (20.0, 0.0)), (-26.0, -1.0, (-20.0, 0.0))]:
        st = state_at(interp, START[0] + x * 1e-3, START[1] + y * 1e-3, z)
        xd = interp.arm.forward(interp.update(st, 0.0).q_d)
        assert xd[:2] == pytest.approx((START[0] + aim[0] * 1e-3, START[1] + aim[1] * 1e-3), abs=1e-7)
    r = load(
        tmp_path,
        """
type = "point"
point_mm = [5.0, 0.0, 0.0]
capture_radius_mm = 1.0
zone2_width_mm = 2.0
""",
    )
    interp = build_interpreter(r)
    near = state_at(interp, START[0] + 0.0055, START[1] + 0.0003, z)
    xd = interp.arm.forward(interp.update(near, 0.0).q_d)
    assert xd[:2] == pytest.approx((START[0] + 0.005, START[1]), abs=1e-7), "captured: held at the point"
    far = state_at(interp, START[0] + 0.015, START[1], z)
    assert interp.update(far, 0.0).q_d == pytest.approx(far.q), "free: stays where the hand left it"


def test_slices_along_z(tmp_path):
    r = load(
        tmp_path,
        """
type = "slices"
zone2_width_mm = 5.0
[[constraint.slices]]
z_mm = -10.0
radius_mm = 20.0
[[constraint.slices]]
z_mm = 10.0
radius_mm = 30.0
""",
    )
    c = build_constraint(r)
    z0 = r.constraint["slices"][0]["z_m"] + 0.01  # the start height
    assert c.query(START[0] + 0.024, START[1], z0).zone == 2
    assert c.query(START[0] + 0.026, START[1], z0).zone == 3
    assert c.monitor_region()["radius_m"] == pytest.approx(0.03, abs=1e-6)


def test_a_rotated_and_a_tilted_volume(tmp_path):
    body = """
type = "points"
points_mm = [[-30, -10], [30, -10], [30, 10], [-30, 10]]
zone2_width_mm = 3.0
rotation_deg = [0.0, 0.0, 90.0]
"""
    r = load(tmp_path, body)
    c = build_constraint(r)
    assert isinstance(c, ClosedVolume)  # note 3: the points turned before the table is built
    assert c.query(START[0], START[1] + 0.02, 0.0).zone != 3 and c.query(START[0] + 0.02, START[1], 0.0).zone == 3
    r = load(tmp_path, body.replace("[0.0, 0.0, 90.0]", "[20.0, 0.0, 0.0]"))
    c = build_constraint(r)
    assert isinstance(c, Placed) and c.outline(c.monitor_region()["z_min_m"] + 0.02)


def test_dome_and_composite(tmp_path):
    dome = """
type = "dome"
radius_mm = 20.0
z_range_mm = [-4.0, 16.0]
dome_radius_mm = 12.0
zone2_width_mm = 2.0
"""
    with pytest.raises(ScenarioError, match=r"start .* is in zone III"):
        load(tmp_path, dome, hand="boundary_radius_mm = 15.0")  # the start would be inside the dome
    r = load(tmp_path, dome + "centre_mm = [146.0, 157.0]\n", hand="boundary_radius_mm = 15.0")
    c = build_constraint(r)
    assert isinstance(c.inner, SolidConstraint)
    assert c.query(START[0] + 0.016, START[1], 0.0).zone == 3  # on the axis: inside the dome
    assert c.query(START[0], START[1], 0.0).zone == 1
    r = load(
        tmp_path,
        """
type = "composite"
op = "union"
zone2_width_mm = 2.0
[[constraint.parts]]
kind = "column"
radius_mm = 10.0
z_range_mm = [-10.0, 10.0]
[[constraint.parts]]
kind = "ball"
radius_mm = 8.0
offset_mm = [0.0, 0.0, -10.0]
""",
    )
    c = build_constraint(r)
    assert c.query(START[0], START[1], -0.016).zone != 3  # in the ball below the column
    assert c.query(START[0] + 0.009, START[1], -0.016).zone == 3
    assert r.hand.boundary_radius_m == pytest.approx(0.015)


@pytest.mark.parametrize(
    "body, message",
    [
        ('type = "spiral"\nzone2_width_mm = 2.0', "constraint.type = 'spiral': must be one of circle, points, slices"),
        ('type = "trajectory"\npoints_mm = [[0, 0], [10, 0]]\nzone2_width_mm = 1.0', "constraint.width_mm: missing"),
        ('type = "trajectory"\npoints_mm = [[0, 0]]\nwidth_mm = 4.0\nzone2_width_mm = 1.0', "give at least 2"),
        ('type = "trajectory"\npoints_mm = [[0, 0], [10, 0, 1]]\nwidth_mm = 4.0\nzone2_width_mm = 1.0', "mixes points"),
        ('type = "trajectory"\npoints_mm = [[0, 0], [10, 0]]\nwidth_mm = 4.0\nzone2_width_mm = 3.0', "wider than half the groove"),
        ('type = "trajectory"\npoints_mm = [[0, 0], [10, 0]]\nwidth_mm = 4.0\nlength_limit_mm = -3\nzone2_width_mm = 1.0', "constraint.length_limit_mm = -3.0: must be positive"),
        ('type = "points"\npoints_mm = [[0, 0], [10, 0], [10, 10]]\nzone2_width_mm = 1.0', "at least 4"),
        ('type = "points"\npoints_mm = [[5, 5], [10, 5], [10, 10], [5, 10]]\nzone2_width_mm = 1.0', "does not enclose its centre"),
        ('type = "points"\npoints_mm = [[-10, -10], [10, -10], [10, 10], [-10, 10]]\nzone2_width_mm = 12.0', "wider than the region"),
        ('type = "dome"\nradius_mm = 10.0\nz_range_mm = [-4.0, 16.0]\ndome_radius_mm = 10.0\nzone2_width_mm = 2.0', "constraint.dome_radius_mm = 10: the dome is as wide as the column"),
        ('type = "column"\nradius_mm = 10.0\nz_range_mm = [4.0, -4.0]\nzone2_width_mm = 2.0', "constraint.z_range_mm = [4.0, -4.0]: must go from low to high"),
        ('type = "column"\nradius_mm = 3.0\nz_range_mm = [-4.0, 4.0]\nzone2_width_mm = 5.0', "wider than the region allows"),
        ('type = "cone"\nradius_top_mm = 10.0\nz_range_mm = [-4.0, 4.0]\nzone2_width_mm = 1.0\nrotation_deg = [0.0, 0.0, 400.0]', "constraint.rotation_deg"),
        ('type = "composite"\nop = "union"\nzone2_width_mm = 1.0\n[[constraint.parts]]\nkind = "column"\nradius_mm = 5.0', "constraint.parts: give at least two"),
        ('type = "composite"\nop = "xor"\nzone2_width_mm = 1.0', "constraint.op = 'xor'"),
        ('type = "composite"\nop = "union"\nzone2_width_mm = 1.0\n[[constraint.parts]]\nkind = "torus"\n[[constraint.parts]]\nkind = "ball"\nradius_mm = 5.0', "constraint.parts[0].kind = 'torus'"),
        (
            'type = "composite"\nop = "union"\nzone2_width_mm = 1.0\n[[constraint.parts]]\nkind = "ball"\nradius_mm = 5.0\nradius_top_mm = 3\n[[constraint.parts]]\nkind = "ball"\nradius_mm = 5.0',
            "[constraint.parts[0]] has unknown field(s) radius_top_mm",
        ),
        ('type = "slices"\nzone2_width_mm = 1.0\n[[constraint.slices]]\nz_mm = 0.0\nradius_mm = 10.0', "constraint.slices: give at least two"),
        (
            'type = "slices"\nzone2_width_mm = 1.0\n[[constraint.slices]]\nz_mm = 0.0\nradius_mm = 10.0\n[[constraint.slices]]\nz_mm = 5.0\nradius_mm = 10.0\n'
            "[[constraint.slices]]\nz_mm = 20.0\nradius_mm = 10.0",
            "equally spaced",
        ),
        ('type = "slices"\nzone2_width_mm = 1.0\n[[constraint.slices]]\nz_mm = 5.0\nradius_mm = 10.0\n[[constraint.slices]]\nz_mm = 0.0\nradius_mm = 10.0', "increasing z"),
        ('type = "slices"\nzone2_width_mm = 1.0\n[[constraint.slices]]\nz_mm = 0.0\n[[constraint.slices]]\nz_mm = 5.0\nradius_mm = 10.0', "constraint.slices[0]: give either points_mm or radius_mm"),
        ('type = "point"\nzone2_width_mm = 1.0\ncapture_radius_mm = 5.0\nfree_radius_mm = 5.0', "free radius"),
        ('type = "column"\nradius_mm = 10.0\nzone2_width_mm = 1.0\ncentre_mm = [400.0, 0.0]', "reach"),
    ],
)
def test_bad_constraint_fields_are_named(tmp_path, body, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load(tmp_path, body)


def test_a_shape_without_one_radius_needs_the_hands_radius(tmp_path):
    with pytest.raises(ScenarioError, match=re.escape("hand.boundary_radius_mm") + ".*trajectory constraint has no single radius"):
        load(tmp_path, 'type = "trajectory"\npoints_mm = [[0, 0], [10, 0]]\nwidth_mm = 4.0\nzone2_width_mm = 1.0', hand="")


@pytest.mark.parametrize(
    "name, in_zone_three",
    [("trajectory", False), ("dome", True), ("kidney", True)],
)
def test_the_examples_keep_the_cutter_inside(tmp_path, name, in_zone_three):
    """2 s of each shipped example: the hand takes the cutter to the boundary (for the groove,
    into its zone II, where the rising gains hold it off the wall) and no further than 1 mm."""
    from knee_ctl.processes.lockstep import run_sim

    path = resources.files("knee_ctl").joinpath(f"scenarios/{name}.toml")
    s = run_sim(scenario.load(Path(str(path))), 2.0, tmp_path)
    assert s["max_penetration_mm"] < 1.0
    assert [e["cause"] for e in s["safe_state_entries"]] == ["stop"], "the position monitor never tripped"
    if in_zone_three:
        assert s["time_in_zone_s"]["zone3"] > 0.2, "the hand pushes the cutter to the boundary"
    else:
        assert s["time_in_zone_s"]["zone2"] > 1.0, "the hand pushes the cutter against the groove's side"
    assert (tmp_path / "xy.png").stat().st_size > 0
