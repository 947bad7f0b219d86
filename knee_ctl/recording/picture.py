"""A picture of the recorded 3D scene: the ``foxglove.SceneUpdate`` messages read back from a
run.mcap, drawn with matplotlib's 3D axes, beside the cutter's position from the same tick's
``/knee/state`` (the telemetry) — so the picture shows whether the scene's geometry is where
the telemetry says. ``python -m knee_ctl.recording.picture RUN/run.mcap OUT.png``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from knee_ctl.recording import channels as ch
from knee_ctl.recording.read import read_recording


def _points(line) -> np.ndarray:
    return np.array([[p.x, p.y, p.z] for p in line.points])


def frame_origin(transforms) -> np.ndarray:
    """The last child frame's origin in the base frame, composing a chain of FrameTransforms
    that each translate along their parent's x and z and turn about z (the arm's)."""
    x = y = z = yaw = 0.0
    for t in transforms.transforms:
        dx, dz = t.translation.x, t.translation.z
        x, y, z = x + dx * math.cos(yaw), y + dx * math.sin(yaw), z + dz
        yaw += 2 * math.atan2(t.rotation.z, t.rotation.w)
    return np.array([x, y, z])


def draw_scene(path: str | Path, out: str | Path, at_fraction: float = 0.75) -> dict[str, float]:
    """Draws the scene at `at_fraction` of the recording; returns the cutter's position in
    the scene and in the telemetry at that tick, m, and their distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = read_recording(path)
    scenes, times = rec.topics[ch.SCENE_TOPIC].messages, rec.topics[ch.SCENE_TOPIC].log_times
    k = int(at_fraction * (len(scenes) - 1))
    entities: dict[str, object] = {}
    for m in scenes[: k + 1]:  # the scene as a viewer holds it at that time: the newest of each entity
        for e in m.entities:
            entities[e.id] = e
    st = rec.topics[ch.STATE_TOPIC]
    j = st.log_times.index(times[k])
    tel_xyz = np.array(st.messages[j]["cutter_xyz_m"])
    # The sphere hangs on the cutter's /tf frame: composed from the joints' frames at that time.
    tf = rec.topics[ch.TF_TOPIC]
    scene_xyz = frame_origin(tf.messages[tf.log_times.index(times[k])])

    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    mm = 1e3
    for eid, colour, label in (("boundary", "#d62728", "zone II/III boundary"), ("zone2", "#f0a020", "zone I/II surface")):
        pts = _points(entities[eid].lines[0]) * mm  # type: ignore[attr-defined]
        segs = pts.reshape(-1, 2, 3)
        for n, s in enumerate(segs):
            ax.plot(s[:, 0], s[:, 1], s[:, 2], color=colour, lw=0.6, label=label if n == 0 else None)
    cyl = entities["monitor_region"].cylinders[0]  # type: ignore[attr-defined]
    c, r, h = cyl.pose.position, cyl.size.x / 2, cyl.size.z
    a = np.linspace(0, 2 * np.pi, 60)
    for z in (c.z - h / 2, c.z + h / 2):
        ax.plot((c.x + r * np.cos(a)) * mm, (c.y + r * np.sin(a)) * mm, np.full_like(a, z * mm), color="#3aa6d9", lw=0.8, ls="--", label="position monitor region" if z < c.z else None)
    if "cut" in entities and entities["cut"].cubes:  # type: ignore[attr-defined]
        cut = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for q in entities["cut"].cubes]) * mm  # type: ignore[attr-defined]
        ax.scatter(cut[:, 0], cut[:, 1], cut[:, 2], s=2, color="#b8a878", alpha=0.5, label=f"cut so far ({len(cut)} voxels of 1 mm)")
    arm = _points(entities["arm"].lines[0]) * mm  # type: ignore[attr-defined]
    ax.plot(arm[:, 0], arm[:, 1], arm[:, 2], "-o", color="#555", lw=3, ms=4, label="arm links (base, elbow, cutter)")
    ax.scatter(*(scene_xyz * mm), s=120, color="#1f5fd0", label="cutter (SceneUpdate)")
    ax.scatter(*(tel_xyz * mm), s=30, marker="x", color="k", label="cutter from /knee/state (telemetry)")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    d = float(np.linalg.norm(scene_xyz - tel_xyz))
    t = (times[k] - rec.epoch_ns) / 1e9
    ax.set_title(f"{Path(path).name}: the scene at t = {t:.2f} s, read back from its SceneUpdate messages\ncutter in the scene vs. in the telemetry: {d * 1e6:.2f} µm apart", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return {"t_s": t, "scene_x_m": float(scene_xyz[0]), "scene_y_m": float(scene_xyz[1]), "scene_z_m": float(scene_xyz[2]), "distance_m": d}


if __name__ == "__main__":
    print(draw_scene(sys.argv[1], sys.argv[2]))
