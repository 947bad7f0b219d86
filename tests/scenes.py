"""Helpers for the tests that read the recording's /scene (Foxglove SceneUpdate) messages."""

from __future__ import annotations

import numpy as np

from knee_ctl.recording import channels as ch


def line_points(entity) -> np.ndarray:
    """An entity's first line list as an (n, 3) array, m."""
    return np.array([[p.x, p.y, p.z] for p in entity.lines[0].points])


def boundaries(rec, epoch_ns: int = 0) -> list[tuple[int, np.ndarray]]:
    """(log time − `epoch_ns`, boundary points) of every scene message that carries the boundary."""
    topic = rec.topics[ch.SCENE_TOPIC]
    out = []
    for ns, m in zip(topic.log_times, topic.messages, strict=True):
        e = {x.id: x for x in m.entities}
        if "boundary" in e:
            out.append((ns - epoch_ns, line_points(e["boundary"])))
    return out


def assert_the_boundary_swapped(rec, epoch_ns: int, t_swap_ns: int, old, new) -> float:
    """The scene's boundary is `old`'s until the swap at `t_swap_ns` (the recording's time less
    `epoch_ns`) and `new`'s (not `old`'s) from then on, sent at once: at most one scene
    message (one built before the swap reached the recorder) comes between the swap and the
    new boundary, not the fifty to the next 1 s re-send. Counted in messages, not timed, so a
    stall of the machine changes nothing. Returns how long after the swap the new boundary
    came, s (for the log)."""
    scenes = boundaries(rec, epoch_ns)
    before = [b for ns, b in scenes if ns < t_swap_ns]
    after = [(ns, b) for ns, b in scenes if ns >= t_swap_ns]
    assert before and len(after) >= 2
    assert all(np.max(np.abs(old.penetration_many(b))) < 2e-4 for b in before), "the scenario's boundary until the swap"
    between = [ns for ns in rec.topics[ch.SCENE_TOPIC].log_times if t_swap_ns <= ns - epoch_ns < after[0][0]]
    assert len(between) <= 1, f"{len(between)} scene messages between the swap and its boundary: not sent at once"
    for _, b in after:
        assert np.max(np.abs(new.penetration_many(b))) < 2e-4, "the drawn constraint's boundary from the swap on"
        assert np.max(np.abs(old.penetration_many(b))) > 2e-3, "not the scenario's"
    return (after[0][0] - t_swap_ns) / 1e9
