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


def test_a_reader_that_follows_a_target_stopped_by_a_signal_is_not_the_cause(monkeypatch):
    """The target's final state comes before its process exits, whoever ended it: a reader
    (the handpiece) that followed it and exited first is its part in the end, so the cause the
    run names is the target's signal, not the reader."""
    import signal
    import threading

    from knee_ctl.processes import launcher

    monkeypatch.setattr(launcher, "STOP_LINE_WAIT_S", 3.0)
    watch = _Watch()
    with _child("import sys; sys.stdin.readline()") as host, _child("import sys; sys.stdin.readline()") as target, _child("pass") as reader:
        reader.name = "handpiece"
        reader.popen.wait(10)
        threading.Timer(0.3, target.popen.send_signal, (signal.SIGTERM,)).start()  # its exit trails the reader's
        event = watch.check(reader, clean_end_ok=lambda: launcher._follows_the_stop(host, target))
        assert event is not None and event["expected"], event
        target.popen.wait(10)
        assert watch.check(target, clean_end_ok=lambda: launcher._stop_asked(host, True)) is not None
        assert watch.failures and watch.failures[0].startswith("target killed by SIGTERM"), watch.failures


def test_a_reader_that_exits_while_the_target_goes_on_is_named(monkeypatch):
    from knee_ctl.processes import launcher

    monkeypatch.setattr(launcher, "STOP_LINE_WAIT_S", 0.3)
    with _child("import sys; sys.stdin.readline()") as host, _child("import sys; sys.stdin.readline()") as target, _child("pass") as reader:
        reader.popen.wait(10)
        event = _Watch().check(reader, clean_end_ok=lambda: launcher._follows_the_stop(host, target))
    assert event is not None and not event["expected"] and "before it was asked to end" in event["event"]


def test_a_host_that_lost_its_target_is_named_after_the_target_it_followed():
    """A target stopped by a signal writes its final state, which the host follows out (exit
    TARGET_LOST), before the target's own process has exited: the host's end is seen first, but
    the cause the run names is the target's, whose last line gave the signal."""
    from knee_ctl.processes.launcher import TARGET_LOST

    watch = _Watch()
    code = f"import sys; sys.exit({TARGET_LOST})"
    host = _Proc("host", subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    host.popen.wait(10)
    assert watch.check(host, follows={TARGET_LOST: "target"})["follows"] == "target"
    with _child('import json; print(json.dumps({"final_tick": 1, "signal": "SIGTERM"}), flush=True)') as target:
        target.start_readers()
        target.popen.wait(10)
        target.close()
        event = watch.check(target, clean_end_ok=True)
    host.popen.communicate(timeout=10)
    assert event is not None and event["event"] == "stopped by SIGTERM (exit code 0)" and not event["expected"]
    assert [f.split(" at ")[0] for f in watch.failures] == ["target stopped by SIGTERM (exit code 0)", f"host exited with code {TARGET_LOST}"]
    # A host that lost a target nobody stopped unasked is the cause itself.
    alone = _Watch()
    lost = _Proc("host", subprocess.Popen([sys.executable, "-c", code]))
    lost.popen.wait(10)
    alone.check(lost, follows={TARGET_LOST: "target"})
    assert alone.failures[0].startswith(f"host exited with code {TARGET_LOST}")
