"""The recording's 3D scene and frames, read back from a lockstep run's run.mcap: the geometry in
the messages is where the telemetry and the scenario say it is."""

import json
import math
from importlib import resources

import numpy as np
import pytest

from knee_ctl.config.scenario import build_arm, build_constraint
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.recording import channels as ch
from knee_ctl.recording.mcap_reader import read_recording
from knee_ctl.recording.picture import draw_scene, frame_origins
from scenes import assert_the_boundary_swapped, line_points


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, default_resolved):
    out = tmp_path_factory.mktemp("sim")
    run_sim(default_resolved, 2.0, out)
    return out, read_recording(out / "run.mcap")


def test_the_scene_draws_the_arm_and_cutter_where_the_telemetry_says(recorded, default_resolved):
    _, rec = recorded
    arm = build_arm(default_resolved)
    states = dict(zip(rec.topics[ch.STATE_TOPIC].log_times, rec.topics[ch.STATE_TOPIC].messages, strict=True))
    scenes = rec.topics[ch.SCENE_TOPIC]
    tfs = dict(zip(rec.topics[ch.TF_TOPIC].log_times, rec.topics[ch.TF_TOPIC].messages, strict=True))
    assert len(scenes.messages) >= 2.0 / 0.02 - 1, "50 Hz of target time"
    for ns, m in zip(scenes.log_times, scenes.messages, strict=True):
        q = states[ns]["q"]
        e = {x.id: x for x in m.entities}
        p = e["cutter"].spheres[0].pose.position
        assert e["cutter"].frame_id == "cutter" and (p.x, p.y, p.z) == (0.0, 0.0, 0.0), "the cutter hangs on its /tf frame"
        assert "arm" not in e, "the links are solid parts on their frames, not a line"
        frames = frame_origins(tfs[ns])
        assert np.allclose(frames["elbow"][:2], [arm.l1_m * math.cos(q[0]), arm.l1_m * math.sin(q[0])], atol=1e-12), "the elbow (eq. 6.1)"
        assert np.allclose(frames["cutter"], arm.forward(q), atol=1e-12)
    # The links: boxes of the rig's lengths from the shoulder and from the elbow, each along its
    # frame's x, so that the frames above carry them to the elbow and to the cutter.
    first = {x.id: x for x in scenes.messages[0].entities}
    for eid, frame, length in (("upper_arm", "shoulder", arm.l1_m), ("forearm", "elbow", arm.l2_m)):
        box = first[eid].cubes[0]
        assert first[eid].frame_id == frame and math.isclose(box.size.x, length) and math.isclose(box.pose.position.x, length / 2), eid
        assert (box.pose.position.y, box.pose.position.z) == (0.0, 0.0)


def test_the_boundary_and_monitor_region_are_the_scenarios(recorded, default_resolved):
    _, rec = recorded
    first = {x.id: x for x in rec.topics[ch.SCENE_TOPIC].messages[0].entities}
    constraint = build_constraint(default_resolved)
    pts = line_points(first["boundary"])
    assert len(pts) > 100
    assert np.max(np.abs(constraint.penetration_many(pts))) < 2e-4, "the drawn boundary lies on the zone II/III boundary"
    inner = line_points(first["zone2"])
    assert np.allclose(constraint.penetration_many(inner), -constraint.zone2_width_m, atol=3e-4), "the zone I/II surface, one zone II width inside"
    c = first["monitor_region"].cylinders[0]
    reg = default_resolved.target.monitor.region
    assert math.isclose(c.size.x / 2, reg.radius_m) and math.isclose(c.size.z, reg.z_max_m - reg.z_min_m)
    assert math.isclose(c.pose.position.x, reg.centre_m[0]) and math.isclose(c.pose.position.y, reg.centre_m[1])


def test_the_joint_frames_compose_to_the_cutter(recorded, default_resolved):
    _, rec = recorded
    arm = build_arm(default_resolved)
    states = dict(zip(rec.topics[ch.STATE_TOPIC].log_times, rec.topics[ch.STATE_TOPIC].messages, strict=True))
    for ns, m in list(zip(rec.topics[ch.TF_TOPIC].log_times, rec.topics[ch.TF_TOPIC].messages, strict=True))[::10]:
        x, y, z, yaw = 0.0, 0.0, 0.0, 0.0
        for t in m.transforms:  # base → carriage → shoulder → elbow → cutter, each about z
            dx, dz = t.translation.x, t.translation.z
            x, y, z = x + dx * math.cos(yaw), y + dx * math.sin(yaw), z + dz
            yaw += 2 * math.atan2(t.rotation.z, t.rotation.w)
        assert np.allclose([x, y, z], arm.forward(states[ns]["q"]), atol=1e-12)


@pytest.mark.slow
def test_the_picture_of_the_scene_matches_the_telemetry(recorded, tmp_path):
    out, _ = recorded
    figures = draw_scene(out / "run.mcap", tmp_path / "scene.png")
    assert (tmp_path / "scene.png").stat().st_size > 20_000
    assert figures["distance_m"] < 1e-9


def test_the_shipped_layout_names_recorded_topics(recorded):
    _, rec = recorded
    layout = json.loads(resources.files("knee_ctl").joinpath("data/foxglove/knee_ctl_layout.json").read_text())
    panels = layout["configById"]
    assert any(k.startswith("3D!") for k in panels) and any(k.startswith("RosOut!") for k in panels)
    topics = {p["value"].split(".")[0] for v in panels.values() for p in v.get("paths", [])}
    topics |= set(panels["3D!knee"]["topics"]) | {panels["RosOut!log"]["topicToRender"]}
    assert topics <= rec.topics.keys(), f"the layout names topics the recording lacks: {topics - rec.topics.keys()}"
    fields = {p["value"].split(".", 1)[1].split("[")[0] for v in panels.values() for p in v.get("paths", [])}
    assert fields <= {k for t in (ch.STATE_TOPIC, ch.CYCLE_TOPIC) for k in rec.topics[t].messages[0]}


def test_a_constraint_drawn_during_the_run_becomes_the_scenes_boundary(tmp_path, default_resolved):
    """A drawing the host swaps in mid-run: from the swap on, the /scene boundary is the new
    constraint's (at once, not at the next 1 s re-send), and before it the scenario's."""

    from knee_ctl.control.swaps import RESULT, ConstraintSwaps
    from knee_ctl.processes.lockstep import LockstepWorld
    from knee_ctl.recording.mcap_writer import Recording

    r = default_resolved
    rec = Recording(tmp_path / "run.mcap", r, "sim")
    rec.anchor(0, 0)
    world = LockstepWorld(r, None, rec)
    interp = build_interpreter(r)
    old = interp.constraint
    swaps = ConstraintSwaps.for_run(r, old)
    try:
        for i in range(round(1.5 / r.rates.ts1_s)):
            world.cycle(interp, swaps)
            rec.states(world.sim.drain())
            if i == 61:  # mid-way between two 1 s re-sends of the static entities
                x = interp.arm.forward(world.state.q)
                cx, cy = (np.asarray(x[:2]) + r.constraint["centre_m"]) / 2  # about the cutter, inside the scenario's
                hexagon = np.array([[cx + 0.012 * math.cos(a), cy + 0.012 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)])
                swaps.take(3, hexagon, interp.constraint, interp.arm, x)
    finally:
        world.close()
        rec.close()
    assert swaps.answer == (3, RESULT["IN_FORCE"]) and swaps.swaps == 1
    t_swap_ns = round(swaps.history[0][0] * 1e9)
    new = interp.constraint
    back = read_recording(tmp_path / "run.mcap")
    assert_the_boundary_swapped(back, 0, t_swap_ns, old, new)
    logs = [m.message for m in back.topics[ch.LOG_TOPIC].messages]
    assert any("drawn constraint 3 in force" in t for t in logs), logs


def test_an_outline_is_drawn_with_its_own_vertices_within_the_tolerance():
    """A traced contour's slice has hundreds of thousands of vertices; the scene draws those
    that keep the drawing within DRAW_TOLERANCE_M of the slice's own polyline."""
    from knee_ctl.constraint import PolarTable
    from knee_ctl.constraint.nearest import SegmentChain
    from knee_ctl.recording.scene import DRAW_TOLERANCE_M, drawn

    a = np.linspace(0.0, 2 * math.pi, 2000, endpoint=False)
    r = 0.02 * (1 + 0.15 * np.sin(5 * a))
    curve = PolarTable.from_points(np.column_stack((r * np.cos(a), r * np.sin(a))), (0.0, 0.0), 2e-3).outer_curve
    line = np.vstack((curve, curve[:1]))
    shown = drawn(line)
    assert 10 < len(shown) < len(line) / 20, "far fewer vertices"
    assert np.array_equal(shown[0], shown[-1]), "still closed"
    assert {tuple(p) for p in shown} <= {tuple(p) for p in line}, "the drawing's vertices are the polyline's own"
    assert np.max(SegmentChain(shown, closed=False).nearest(line)[1]) <= DRAW_TOLERANCE_M * (1 + 1e-9)


def test_the_shipped_urdf_is_the_rigs_and_its_links_are_the_tf_frames(recorded, default_resolved):
    """thesis_arm.urdf is what knee_ctl.recording.urdf makes of the built-in rig; its joints
    chain the /tf frames in the order published, with the rig's link lengths."""
    import xml.etree.ElementTree as ET

    from knee_ctl.recording.urdf import LINKS, arm_urdf

    shipped = resources.files("knee_ctl").joinpath("data/foxglove/thesis_arm.urdf").read_text()
    assert shipped == arm_urdf(default_resolved), "regenerate it: python -m knee_ctl.recording.urdf > knee_ctl/data/foxglove/thesis_arm.urdf"
    robot = ET.fromstring(shipped)
    assert [link.get("name") for link in robot.findall("link")] == list(LINKS)
    chain = [(j.find("parent").get("link"), j.find("child").get("link")) for j in robot.findall("joint")]
    _, rec = recorded
    published = [(t.parent_frame_id, t.child_frame_id) for t in rec.topics[ch.TF_TOPIC].messages[0].transforms]
    assert chain == published
    x = {j.get("name"): float(j.find("origin").get("xyz").split()[0]) for j in robot.findall("joint")}
    a = default_resolved.rig.arm
    assert math.isclose(x["theta2"], a.l1_m) and math.isclose(x["tool"], a.l2_m)
    # The recording carries it too, for the layout's URDF layer (its topic source).
    assert rec.topics[ch.ROBOT_DESCRIPTION_TOPIC].messages[0]["data"] == shipped
    layout = json.loads(resources.files("knee_ctl").joinpath("data/foxglove/knee_ctl_layout.json").read_text())
    assert layout["configById"]["3D!knee"]["layers"]["urdf"]["topic"] == ch.ROBOT_DESCRIPTION_TOPIC
