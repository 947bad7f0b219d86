"""A picture of the recorded 3D scene: the ``foxglove.SceneUpdate`` messages read back from a
run.mcap, drawn with matplotlib's 3D axes, beside the cutter's position from the same tick's
``/knee/state`` (the telemetry) — so the picture shows whether the scene's geometry is where
the telemetry says. ``python -m knee_ctl.recording.picture RUN/run.mcap OUT.png``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.recording import channels as ch
from knee_ctl.recording.mcap_reader import Recorded, read_recording


def _points(line: Any) -> np.ndarray:  # a decoded foxglove LinePrimitive
    return np.array([[p.x, p.y, p.z] for p in line.points])


def frame_origins(transforms: Any) -> dict[str, np.ndarray]:  # a decoded foxglove FrameTransforms
    """Each child frame's origin in the base frame, composing a chain of FrameTransforms that
    each translate along their parent's x and z and turn about z (the arm's)."""
    x = y = z = yaw = 0.0
    out: dict[str, np.ndarray] = {}
    for t in transforms.transforms:
        dx, dz = t.translation.x, t.translation.z
        x, y, z = x + dx * math.cos(yaw), y + dx * math.sin(yaw), z + dz
        yaw += 2 * math.atan2(t.rotation.z, t.rotation.w)
        out[t.child_frame_id] = np.array([x, y, z])
    return out


def frame_origin(transforms: Any) -> np.ndarray:
    """The last child frame's origin in the base frame (see ``frame_origins``)."""
    return list(frame_origins(transforms).values())[-1]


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
    frames = frame_origins(tf.messages[tf.log_times.index(times[k])])
    scene_xyz = frames["cutter"]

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
    # The links hang on the shoulder's and the elbow's frames, each along its frame's x.
    arm = np.array([frames[f] for f in ("shoulder", "elbow", "cutter") if f in frames]) * mm
    ax.plot(arm[:, 0], arm[:, 1], arm[:, 2], "-o", color="#555", lw=3, ms=4, label="arm links (shoulder, elbow, cutter), from their /tf frames")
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


def bone_at(rec: Recorded, t_s: float) -> dict[str, object]:
    """The workpiece's entities on /scene/bone as a viewer holds them at target time `t_s`:
    each entity's newest, less those deleted since."""
    msgs, times = rec.topics[ch.BONE_TOPIC].messages, rec.topics[ch.BONE_TOPIC].log_times
    held: dict[str, object] = {}
    for m, ns in zip(msgs, times, strict=True):
        if (ns - rec.epoch_ns) / 1e9 > t_s + 1e-9:
            break
        for d in m.deletions:
            held.pop(d.id, None)
        for e in m.entities:
            held[e.id] = e
    return held


def _triangles_of(entities: dict[str, object]) -> tuple[np.ndarray, np.ndarray]:
    """Every triangle (n, 3, 3) m of the entities and its colour (n, 4): its vertices' mean, or the primitive's."""
    tris, colours = [], []
    for e in entities.values():
        for t in e.triangles:  # type: ignore[attr-defined]
            pts = np.array([[q.x, q.y, q.z] for q in t.points])
            idx = np.array(t.indices, dtype=np.int64).reshape(-1, 3)
            tris.append(pts[idx])
            if len(t.colors):
                c = np.array([[q.r, q.g, q.b, q.a] for q in t.colors])
                colours.append(c[idx].mean(axis=1))
            else:
                colours.append(np.tile([t.color.r, t.color.g, t.color.b, t.color.a], (len(idx), 1)))
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros((0, 4))
    return np.vstack(tris), np.vstack(colours)


def draw_bone(path: str | Path, out: str | Path, during_s: float, box_mm: tuple[tuple[float, float], ...]) -> dict[str, int]:
    """The workpiece from the recording's /scene/bone: as a viewer holds it at `during_s` and
    at the end (coloured by the cut's deviation), the triangles within `box_mm` ((x0, x1),
    (y0, y1), (z0, z1)) drawn; returns the triangles held at each time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # type: ignore[import-untyped]

    rec = read_recording(path)
    end_s = (rec.topics[ch.BONE_TOPIC].log_times[-1] - rec.epoch_ns) / 1e9
    fig = plt.figure(figsize=(13, 6))
    counts: dict[str, int] = {}
    lo, hi = np.array([b[0] for b in box_mm]) / 1e3, np.array([b[1] for b in box_mm]) / 1e3
    for n, (t_s, what) in enumerate(((during_s, "during the run: tiles re-meshed where the cutter removed material"), (end_s, "at the end: coloured by the distance past the plan"))):
        tris, colours = _triangles_of(bone_at(rec, t_s))
        counts[f"{t_s:.2f}"] = len(tris)
        c = tris.mean(axis=1)
        keep = np.all((c >= lo) & (c <= hi), axis=1)
        ax = fig.add_subplot(1, 2, n + 1, projection="3d")
        # Shaded by a light from above and to the side (a viewer's lighting: the colours alone
        # show no relief).
        t = tris[keep]
        normal = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
        light = np.array([-0.4, -0.5, 1.0]) / np.linalg.norm([-0.4, -0.5, 1.0])
        shade = 0.45 + 0.55 * np.clip(normal @ light, 0.0, 1.0)
        rgba = colours[keep].copy()
        rgba[:, :3] *= shade[:, None]
        poly = Poly3DCollection(t * 1e3, facecolors=rgba, edgecolors="none", linewidths=0)
        ax.add_collection3d(poly)
        for a, (x0, x1) in enumerate(box_mm):
            (ax.set_xlim, ax.set_ylim, ax.set_zlim)[a](x0, x1)
        ax.set_box_aspect([x1 - x0 for x0, x1 in box_mm])
        ax.view_init(elev=50, azim=-60)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_title(f"/scene/bone at t = {t_s:.2f} s, {what}\n({len(tris):,} triangles held, {int(keep.sum()):,} drawn)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return counts


if __name__ == "__main__":
    print(draw_scene(sys.argv[1], sys.argv[2]))
