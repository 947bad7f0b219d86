"""What a recording lost, channel by channel: the file's numbers against the writers' counts."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from knee_ctl.recording.losses import CHANNELS, Published, Seen, loss_line, recording_losses, seen_numbers


@given(st.integers(1, 400), st.data())
def test_the_holes_are_the_numbers_missing_between_the_first_and_the_last(n, data):
    kept = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))
    numbers = np.arange(1, n + 1)[np.array(kept, dtype=bool)]
    s = seen_numbers(list(reversed(numbers.tolist())))
    assert s.recorded == len(numbers)
    if len(numbers):
        inside = (numbers[0] <= np.arange(1, n + 1)) & (np.arange(1, n + 1) <= numbers[-1])
        assert s.holes == int(np.sum(inside & ~np.array(kept)))
        assert s.last == numbers[-1]


def test_numbers_the_writer_skipped_are_no_holes():
    ticks = [0, 1, 2, 5, 6, 7]  # the target overran twice: 3 and 4 were never published
    assert seen_numbers(ticks, skipped=2).holes == 0
    assert seen_numbers(ticks, skipped=1).holes == 1


def _seen(**over: Seen) -> dict[str, Seen]:
    return {"state": Seen(100, 0, 99, ended=True), "host_cycle": Seen(12, 0, 12), "command": Seen(13, 0, 13), "can": Seen(20, 0, 20), "handpiece": Seen(9, 0, 10)} | over


FULL = Published(state=100, host_cycle=12, command=13, can=20, handpiece=11)


@given(st.sampled_from(CHANNELS[:4]), st.integers(1, 50))
def test_complete_only_when_every_queued_message_was_written(channel, lost):
    assert recording_losses(_seen(), FULL, True, CHANNELS)["recording_complete"]
    assert not recording_losses(_seen(), FULL, False, CHANNELS)["recording_complete"], "no footer"
    short = Published(**{**FULL.__dict__, channel: getattr(FULL, channel) + lost})
    r = recording_losses(_seen(), short, True, CHANNELS)
    assert not r["recording_complete"]
    assert r["recording_losses"][channel]["lost"] == lost
    assert f"{channel} {lost} of" in (loss_line(r) or "")


def test_the_handpiece_samples_overwritten_are_counted_but_its_frames_decide():
    r = recording_losses(_seen(), FULL, True, CHANNELS)
    assert r["recording_complete"] and r["recording_losses"]["handpiece"] == {"recorded": 9, "published": 11, "overwritten": 2}
    assert loss_line(r) is None


def test_a_writer_that_never_said_its_count_leaves_a_lower_bound_and_no_completeness():
    # The host was killed: its cycles and commands have no count, so only the holes are known.
    published = Published(state=100, can=20, handpiece=11)
    r = recording_losses(_seen(command=Seen(10, 3, 13)), published, True, CHANNELS)
    assert not r["recording_complete"]
    assert r["recording_losses"]["command"] == {"recorded": 10, "published": None, "lost_at_least": 3}
    assert "command at least 3" in (loss_line(r) or "") and "host_cycle unknown" in (loss_line(r) or "")
    # The target's final state written: nothing after it to lose, so its holes are all.
    r = recording_losses(_seen(state=Seen(98, 2, 99, ended=True)), Published(), True, ("state",))
    assert r["recording_losses"]["state"] == {"recorded": 98, "published": None, "lost": 2}


def test_the_counts_come_from_the_writers_reports():
    p = Published.from_reports({"final_tick": 4801, "overruns": 5}, {"host_cycles": 596, "commands_sent": 597}, {"samples_published": 556, "frames_published": 604})
    assert p == Published(state=4797, host_cycle=596, command=597, can=604, handpiece=556)
    assert Published.from_reports(None, {"host_cycles": True}, None) == Published(), "a bool is no count"


def test_report_shows_the_losses():
    """`knee-ctl report` puts the recording's state in its headline and each channel's losses."""
    from knee_ctl.run_folder.report import _headline, _losses

    summary = {"recording_complete": False, **recording_losses(_seen(), Published(**{**FULL.__dict__, "state": 130}), True, CHANNELS)}
    assert "incomplete" in _headline(summary)
    table = _losses(summary)
    assert "<td>30</td>" in table and "state" in table
    assert _losses({}) == ""
