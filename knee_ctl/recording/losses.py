"""What a recording lost, channel by channel: what its file holds against what the run's
writers say they published.

Each queued channel numbers its messages (the state by tick, the host's cycles by their
command's seq, the commands and the CAN frames by seq), so a hole inside what was written is
seen in the file alone (``Seen``); what was lost after the last message written (a recorder
that stopped early, a file cut by a full disk) needs the writer's own count (``Published``:
the target's final tick and overruns, the host's cycles and commands, the handpiece process's
frames and samples). ``recording_losses`` puts them together: ``lost`` is exact when the
writer's count is known, else the holes only, a lower bound (``lost_at_least``).

The handpiece service keeps its newest sample only (one slot, as the target reads it): a
sample published while the recorder was between two turns is overwritten, not queued. Those
are counted (``overwritten``) but do not make a recording incomplete: every frame the devices
sent, from which each sample is built, is on ``/can/frames``, a queued channel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

#: The recording's channels by the summary's names; the last two only in a run with a CAN bus.
CHANNELS = ("state", "host_cycle", "command", "can", "handpiece")
#: Channels whose service keeps the newest sample only (the rest are queued: every message
#: published must be in the file).
SAMPLED = ("handpiece",)


def channels(can_bus: bool) -> tuple[str, ...]:
    return CHANNELS if can_bus else CHANNELS[:3]


class Seen(msgspec.Struct, frozen=True):
    """One channel as its file holds it: messages, the holes between them, the last number."""

    recorded: int
    holes: int
    last: int | None = None
    #: The state only: the last message written is the target's final state (nothing after it).
    ended: bool = False


def seen_numbers(numbers: np.ndarray | list[int], skipped: int = 0) -> Seen:
    """`numbers`: the channel's message numbers as written (any order); `skipped`: numbers the
    writer itself skipped between the first and the last (the target's overruns)."""
    n = np.unique(np.asarray(numbers, dtype=np.int64))
    if len(n) == 0:
        return Seen(0, 0)
    return Seen(len(n), max(0, int(n[-1] - n[0]) + 1 - len(n) - skipped), int(n[-1]))


@dataclass(frozen=True)
class Published:
    """What each writer says it published (None: not known, its process ended without saying)."""

    state: int | None = None  # the target: its final tick + 1 - its overruns
    host_cycle: int | None = None  # the host's cycles
    command: int | None = None  # the host's commands (its last seq)
    can: int | None = None  # the handpiece process's frames
    handpiece: int | None = None  # the handpiece process's samples

    @classmethod
    def from_reports(cls, target: dict[str, Any] | None, host: dict[str, Any] | None, handpiece: dict[str, Any] | None) -> Published:
        """From the target's final line, the host's summary and the handpiece's counts."""

        def get(d: dict[str, Any] | None, key: str) -> int | None:
            v = (d or {}).get(key)
            return int(v) if isinstance(v, int | float) and not isinstance(v, bool) else None

        final, overruns = get(target, "final_tick"), get(target, "overruns")
        return cls(
            state=None if final is None or overruns is None else final + 1 - overruns,
            host_cycle=get(host, "host_cycles"),
            command=get(host, "commands_sent"),
            can=get(handpiece, "frames_published"),
            handpiece=get(handpiece, "samples_published"),
        )


def recording_losses(seen: dict[str, Seen], published: Published, file_complete: bool, channels: tuple[str, ...]) -> dict[str, Any]:
    """The summary's ``recording_complete`` and ``recording_losses`` for the run's `channels`
    (the handpiece's and the CAN's only in a run with a CAN bus): complete only when the file
    reached its footer and every queued channel lost nothing, which needs its writer's count."""
    out: dict[str, dict[str, Any]] = {}
    complete = file_complete
    for name in channels:
        s = seen.get(name, Seen(0, 0))
        total = getattr(published, name)
        entry: dict[str, Any] = {"recorded": s.recorded, "published": total}
        if name in SAMPLED:
            entry["overwritten"] = None if total is None else max(0, total - s.recorded)
        elif total is not None:
            entry["lost"] = max(0, total - s.recorded)
            complete = complete and entry["lost"] == 0
        elif s.ended:  # the target's final state is written: no tail to lose, the holes are all
            entry["lost"] = s.holes
            complete = complete and s.holes == 0
        else:
            entry["lost_at_least"] = s.holes
            complete = False
        out[name] = entry
    return {"recording_complete": complete, "recording_losses": out}


def loss_line(losses: dict[str, Any]) -> str | None:
    """One line naming every channel that lost messages, or None when none did."""
    parts = []
    for name, e in losses.get("recording_losses", {}).items():
        if e.get("lost"):
            parts.append(f"{name} {e['lost']} of {e['published']}")
        elif e.get("lost_at_least"):
            parts.append(f"{name} at least {e['lost_at_least']}")
        elif "lost_at_least" in e:
            parts.append(f"{name} unknown (its writer never said how many it sent)")
    if not parts and losses["recording_complete"]:
        return None
    return "the recording is incomplete: " + (", ".join(parts) if parts else "the file has no footer") + " (summary.json's recording_losses)"
