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


def assert_the_boundary_swapped(scenes: list[tuple[int, np.ndarray]], t_swap_ns: int, old, new) -> float:
    """The scene's boundary is `old`'s until the swap at `t_swap_ns` and `new`'s (not `old`'s)
    from the first scene message after it on (at once, not at the next 1 s re-send); returns
    how long after the swap that first message came, s."""
    before = [b for ns, b in scenes if ns < t_swap_ns]
    after = [(ns, b) for ns, b in scenes if ns >= t_swap_ns]
    assert before and len(after) >= 2
    assert all(np.max(np.abs(old.penetration_many(b))) < 2e-4 for b in before), "the scenario's boundary until the swap"
    assert after[0][0] - t_swap_ns <= 0.02e9, "the new boundary in the first scene message after the swap, not at the next 1 s re-send"
    for _, b in after:
        assert np.max(np.abs(new.penetration_many(b))) < 2e-4, "the drawn constraint's boundary from the swap on"
        assert np.max(np.abs(old.penetration_many(b))) > 2e-3, "not the scenario's"
    return (after[0][0] - t_swap_ns) / 1e9
