"""The launcher's watch of its children, with real processes: whether a clean exit was asked
for is decided when the exit is seen, not before it (a target may exit between the launcher's
poll and its check, and the host's "stopping" line may trail that exit in its pipe)."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from collections.abc import Iterator

from knee_ctl.processes.launcher import _Proc, _Watch


@contextlib.contextmanager
def _child(code: str) -> Iterator[_Proc]:
    p = _Proc("target", subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    try:
        yield p
    finally:
        if p.popen.poll() is None:
            p.popen.kill()
        p.popen.communicate(timeout=10)  # waits, and closes its pipes


def test_the_question_is_asked_once_the_exit_is_seen_and_only_then():
    asked: list[bool] = []

    def stop_was_asked() -> bool:
        asked.append(True)
        return True

    watch = _Watch()
    with _child("import sys; sys.stdin.readline()") as p:
        assert watch.check(p, clean_end_ok=stop_was_asked) is None and not asked, "a running child: nothing to ask"
    with _child("pass") as p:
        p.popen.wait(10)
        event = watch.check(p, clean_end_ok=stop_was_asked)
        assert event is not None and event["expected"] and asked == [True]
        assert watch.check(p, clean_end_ok=stop_was_asked) is None and asked == [True], "each end reported, and asked about, once"


def test_a_clean_exit_nobody_asked_for_is_named_as_such():
    with _child("pass") as p:
        p.popen.wait(10)
        event = _Watch().check(p, clean_end_ok=lambda: False)
    assert event is not None and not event["expected"] and event["event"] == "exited with code 0 before it was asked to end"
