"""``knee-ctl run``: launches one process per role and watches them.

The host, the handpiece (when the scenario has a CAN bus), the live view (with ``--live``) and
the target share nothing but the run's DPM prefix. Every writer of a service that steers the
robot starts before its readers and names its iceoryx2 publisher id in its ready line; the
launcher hands each id to the readers, which take samples from that publisher alone (the
services admit one publisher each, so no other process can connect while it lives). Each runs in its own session so that Ctrl-C reaches the launcher alone,
which then asks the host to finish (the host stops the target, so the last word the robot
hears is "safe state"; the handpiece ends when it sees the target's final state). At the end
the launcher removes the run's shared-memory files and reports any process's failure.

Every child's end is checked against what the launcher asked for: one that dies, exits or is
stopped (SIGSTOP) while the run goes on, or catches a signal the launcher did not send, is a
failure, named in the summary's `process_events` and on stderr (role, signal or exit code,
time) and the run's exit code is non-zero. The reaper is watched too. When the host dies
without its summary, the launcher builds one from run.mcap, marked incomplete.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import json
import logging
import math
import os
import queue
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import msgspec

from knee_ctl import _native
from knee_ctl.config.scenario import Resolved, ScenarioError, write_resolved
from knee_ctl.processes.cpus import CpuHeld, claim_cpus
from knee_ctl.processes.role import TARGET_LOST
from knee_ctl.processes.squat import squat_line
from knee_ctl.recording.losses import Published, channels, loss_line, recording_losses
from knee_ctl.run_folder.write import STAGE_CUT, STAGE_DERIVE, STAGE_MEASURE, STAGE_STOP, STAGE_WRITE, write_atomically

if TYPE_CHECKING:
    from knee_ctl.run_folder.derived import Derived


#: Lines of each child's stderr the launcher keeps.
STDERR_LINES = 200

log = logging.getLogger(__name__)


class RunError(RuntimeError):
    """The run failed; the message says which process and why."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (timeout, systemd, docker): the same safe stop as Ctrl-C."""


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise Terminated


@dataclass
class _Proc:
    name: str
    popen: subprocess.Popen[str]
    lines: queue.Queue[dict[str, Any]] = field(default_factory=queue.Queue)
    #: Its stderr's last lines (bounded: a process that writes a line a tick for an hour, as
    #: the Foxglove SDK logs a failed write, must not fill the launcher's memory).
    stderr: collections.deque[str] = field(default_factory=lambda: collections.deque(maxlen=STDERR_LINES))
    readers: list[threading.Thread] = field(default_factory=list)
    #: Signals the launcher sent it (an end by one of them is one the launcher asked for).
    asked: set[str] = field(default_factory=set)
    #: The run ended for it (the host's summary came, or the launcher began the stop): its
    #: exit from then on is expected.
    released: bool = False
    #: What the launcher saw of its end or stop (each reported once).
    seen: set[str] = field(default_factory=set)
    #: The signal the process says stopped it (its last line's "signal").
    caught: str | None = None
    #: Its last line that held each key, as read (``_last`` takes the queue's, once).
    latest: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: The stages it has said it reached (the host's STAGE_STOP: the target's end is asked for).
    stages: set[str] = field(default_factory=set)

    def signal(self, sig: signal.Signals) -> None:
        self.asked.add(sig.name)
        with contextlib.suppress(ProcessLookupError):
            self.popen.send_signal(sig)

    def ask_to_end(self) -> None:
        """SIGINT, once: the role's own handler takes it as its stop. A second one could land
        in its interpreter's shutdown, where Python's default handler is back and kills it."""
        if "SIGINT" not in self.asked:
            self.signal(signal.SIGINT)

    def start_readers(self) -> None:
        def out() -> None:
            for line in self.popen.stdout:  # type: ignore[union-attr]
                try:
                    msg = json.loads(line)
                except json.JSONDecodeError:
                    msg = {"text": line.rstrip()}
                if isinstance(msg, dict) and isinstance(msg.get("signal"), str):
                    self.caught = msg["signal"]  # the signal that stopped it, in its own last line
                if isinstance(msg, dict):
                    self.latest.update(dict.fromkeys(msg, msg))
                    if isinstance(msg.get("stage"), str):
                        self.stages.add(msg["stage"])
                self.lines.put(msg)

        def err() -> None:
            for line in self.popen.stderr:  # type: ignore[union-attr]
                self.stderr.append(line.rstrip())

        self.readers = [threading.Thread(target=out, daemon=True), threading.Thread(target=err, daemon=True)]
        for t in self.readers:
            t.start()

    def close(self) -> None:
        """After the process has exited: let the readers reach the end, close the pipes."""
        for t in self.readers:
            t.join(timeout=2.0)
        for f in (self.popen.stdout, self.popen.stderr):
            if f is not None:
                f.close()

    def tail(self) -> str:
        return "\n".join(list(self.stderr)[-15:])


def _is_stopped(pid: int) -> bool:
    """The process is stopped (SIGSTOP, SIGTSTP) or held by a tracer: /proc's state T or t."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2 : stat.rfind(")") + 3] in ("T", "t")


class _Watch:
    """Each child's end and stop, as the launcher sees them, against what it asked for."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.events: list[dict[str, Any]] = []

    def _add(self, proc: _Proc, event: str, expected: bool, follows: str | None = None) -> dict[str, Any]:
        e: dict[str, Any] = {"role": proc.name, "event": event, "time_s": round(time.monotonic() - self.t0, 3), "expected": expected}
        if follows is not None:
            e["follows"] = follows
        self.events.append(e)
        if not expected:
            log.warning("%s %s at %.2f s, unasked", proc.name, event, e["time_s"])
        return e

    def check_stop(self, proc: _Proc | None) -> dict[str, Any] | None:
        """A stop (SIGSTOP) of `proc` while it runs, else None; its end is left for `check`."""
        if proc is None or proc.popen.poll() is not None or "stopped" in proc.seen or not _is_stopped(proc.popen.pid):
            return None
        proc.seen.add("stopped")
        return self._add(proc, "stopped (SIGSTOP or SIGTSTP)", expected=False)

    def check(self, proc: _Proc | None, clean_end_ok: bool | Callable[[], bool] = False, follows: dict[int, str] | None = None) -> dict[str, Any] | None:
        """A new event of `proc` (its end, a stop, or a signal it caught), or None.
        `clean_end_ok`: an exit with code 0 and no signal is its part in the run's end (the
        target's after the host's STOP; a reader's after the target's final state); a callable
        is asked only once the exit is seen, so that what it asks is known by then. `follows`:
        exit codes that say another role's end came first (the host's TARGET_LOST), whose
        event is then named after that role's."""
        if proc is None:
            return None
        rc = proc.popen.poll()
        if rc is None:
            if "stopped" not in proc.seen and _is_stopped(proc.popen.pid):
                proc.seen.add("stopped")
                return self._add(proc, "stopped (SIGSTOP or SIGTSTP)", expected=False)
            return None
        if "end" in proc.seen:
            return None
        proc.seen.add("end")
        if rc < 0:
            name = signal.Signals(-rc).name
            return self._add(proc, f"killed by {name}", expected=proc.released or name in proc.asked)
        if proc.caught is not None:
            return self._add(proc, f"stopped by {proc.caught} (exit code {rc})", expected=proc.caught in proc.asked)
        expected = rc == 0 and (proc.released or (clean_end_ok() if callable(clean_end_ok) else clean_end_ok))
        # A clean exit nobody asked for: a signal its own loop took as a stop (the target's).
        return self._add(proc, f"exited with code {rc}" + (" before it was asked to end" if rc == 0 and not expected else ""), expected=expected, follows=(follows or {}).get(rc))

    @property
    def failures(self) -> list[str]:
        """The ends and stops nobody asked for, the run's cause first: an end that says it
        follows another role's (the host's when its target ended) comes after that role's,
        which the launcher may see later (a signalled target writes its final state, which the
        host follows, before its process exits)."""
        unasked = [e for e in self.events if not e["expected"]]
        roles = {e["role"] for e in unasked}
        ordered = sorted(unasked, key=lambda e: e.get("follows") in roles)
        return [f"{e['role']} {e['event']} at {e['time_s']:.2f} s" for e in ordered]


#: What a run writes per second of it, at most (measured: run.mcap about 0.32 MB/s for the
#: default scenario, its tables and plots less), and the least free space a run starts with.
RUN_BYTES_PER_S = 1_000_000
RUN_BYTES_MIN = 50_000_000
#: A run without a duration (the live view until Ctrl-C) is asked to have room for this long.
OPEN_RUN_S = 3600.0


def space_problem(out: Path, duration_s: float | None) -> str | None:
    """None when the disk of `out` has room for the run's files (twice what it may write),
    else the one line that says how much is missing and what to do."""
    import shutil

    need = max(RUN_BYTES_MIN, 2 * RUN_BYTES_PER_S * (OPEN_RUN_S if duration_s is None else duration_s))
    free = shutil.disk_usage(out).free
    if free >= need:
        return None
    span = "an hour of live run" if duration_s is None else f"a {duration_s:g} s run"
    return f"{out}: {free / 1e6:.0f} MB free on its disk, and {span} needs {need / 1e6:.0f} MB (twice what it may write); free some space or give --out a folder on another disk"


def new_prefix() -> str:
    return f"r{os.getpid()}-{secrets.token_hex(4)}"


def _child_env(extra: dict[str, str] | None) -> dict[str, str]:
    """The children import the launcher's own knee_ctl, whatever the working directory holds
    (`python -m` would otherwise put the cwd, perhaps another checkout, first)."""
    root = str(Path(__file__).resolve().parent.parent)
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, **(extra or {}), "PYTHONPATH": root if not path else root + os.pathsep + path}


def _spawn(name: str, module: str, args: list[str], env: dict[str, str] | None = None) -> _Proc:
    p = subprocess.Popen(
        [sys.executable, "-P", "-m", module, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=_child_env(env),
    )
    proc = _Proc(name, p)
    proc.start_readers()
    return proc


class _Reaper:
    """The reaper process (``knee_ctl.processes.reaper``): it stops the run and removes its
    files if this launcher dies without saying ``done``."""

    def __init__(self, popen: subprocess.Popen[str] | None):
        self.popen = popen
        #: Watched like the roles (its stdout is not read after its ready line).
        self.proc = None if popen is None else _Proc("reaper", popen)

    @classmethod
    def start(cls, prefix: str) -> _Reaper:
        try:
            p = subprocess.Popen(
                [sys.executable, "-P", "-m", "knee_ctl.processes.reaper", "--prefix", prefix],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
                start_new_session=True,
                env=_child_env(None),
            )
            p.stdout.readline()  # type: ignore[union-attr]  # "ready": its signals are set
        except OSError:
            return cls(None)
        return cls(p)

    def watch(self, proc: _Proc) -> _Proc:
        if self.popen is not None and self.popen.poll() is None:
            with contextlib.suppress(OSError):
                self.popen.stdin.write(f"{proc.name.replace(' ', '-')} {proc.popen.pid}\n")  # type: ignore[union-attr]
                self.popen.stdin.flush()  # type: ignore[union-attr]
        return proc

    def release(self) -> None:
        """The run ended here: the reaper has nothing to do."""
        if self.popen is None or self.proc is None:
            return
        self.proc.released = True
        with contextlib.suppress(OSError):
            self.popen.stdin.write("done\n")  # type: ignore[union-attr]
            self.popen.stdin.close()  # type: ignore[union-attr]
        try:
            self.popen.wait(2.0)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        if self.popen.stdout is not None:
            self.popen.stdout.close()


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Ctrl-C and SIGTERM wait while a stop is under way (it is bounded: the host's grace, then
    the others'); the stop already under way is the one they ask for."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _stop(proc: _Proc, grace_s: float) -> None:
    proc.released = True
    if proc.popen.poll() is not None:
        return
    for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 2.0)):
        proc.signal(sig)
        try:
            proc.popen.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def _await_ready(proc: _Proc, timeout_s: float = 20.0, on_live: Callable[[str], None] | None = None) -> dict[str, str]:
    """Waits for the process's ready line; returns the publisher ids it names."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            msg = proc.lines.get(timeout=0.1)
        except queue.Empty:
            msg = None
        if msg and "ready" in msg:
            return {str(k): str(v) for k, v in (msg.get("publishers") or {}).items() if v is not None}
        if msg and "live" in msg and on_live:
            on_live(msg["live"])
        if msg and isinstance(msg.get("note"), str):
            print(f"knee-ctl run: note: {msg['note']}", file=sys.stderr, flush=True)
        if msg and "error" in msg:
            raise RunError(f"{proc.name} refused to start: {msg['error']}")
        if proc.popen.poll() is not None:
            raise RunError(f"{proc.name} exited with code {proc.popen.returncode} before it was ready\n{proc.tail()}")
        if time.monotonic() > deadline:
            raise RunError(f"{proc.name} did not open the shared memory within {timeout_s:.0f} s")


def run(
    resolved: Resolved,
    duration_s: float | None,
    out: Path,
    progress: Callable[[dict[str, Any]], None] | None = None,
    prefix: str | None = None,
    live_port: int | None = None,
    on_live: Callable[[str], None] | None = None,
    foxglove_port: int | None = None,
    on_foxglove: Callable[[str], None] | None = None,
    record: bool = True,
    foxglove_any_if_taken: bool = False,
) -> dict[str, Any]:
    """Runs the scenario with real processes; returns the summary or raises RunError.

        `duration_s` None runs until Ctrl-C. With `live_port` (0: any free port) the live view
        runs as its own process; `on_live` gets its URL, which carries the run's token. The
        recorder writes run.mcap; with `foxglove_port` (0: any free port) a viewer process of its
        own serves the same channels to Foxglove, and `on_foxglove` gets the server's address
    (`foxglove_any_if_taken`: a taken `foxglove_port`, the default one, gives way to any free one). `record` False runs without the recorder
        (the benchmark of its cost)."""
    if resolved.rates.lockstep_only:
        raise ScenarioError("rates.allow_equal_rates: Ts2 = Ts1 is for the lockstep study of Fig. 6.11 (knee-ctl sim, knee-ctl reproduce); a real-time run needs Ts2 < Ts1")
    stale = _native.clean_stale_runs()  # what crashed runs left in shared memory
    prefix = prefix or new_prefix()
    out.mkdir(parents=True, exist_ok=True)
    if record and (problem := space_problem(out, duration_s)):
        raise RunError(problem)  # before anything starts: a recording that fills the disk loses its end
    # The CPUs the loops are pinned to are this run's until it ends (another run's are refused
    # or avoided, and said so): the claim is the first thing taken and the last let go.
    try:
        target_cpu, cpus = claim_cpus(resolved.realtime.target_cpu, resolved.realtime.host_cpu, f"the run in {out.resolve()} (launcher pid {os.getpid()})")
    except CpuHeld as e:
        raise RunError(str(e)) from None
    if target_cpu != resolved.realtime.target_cpu:
        resolved = msgspec.structs.replace(resolved, realtime=msgspec.structs.replace(resolved.realtime, target_cpu=target_cpu))
    for note in cpus.notes:
        log.info("note: %s", note)
    try:
        fox = None if foxglove_port is None else (foxglove_port, foxglove_any_if_taken)
        return _run(resolved, duration_s, out, progress, prefix, live_port, on_live, fox, on_foxglove, record, stale, cpus.notes)
    except RunError as e:
        # A writer of the run refused its slot: a process that is none of the run's took it
        # (its processes are stopped by now, so every live node of the prefix is another's).
        if (squat := squat_line(prefix, {os.getpid()})) is not None:
            raise RunError(f"{squat} ({str(e).split(':', 1)[0]})") from None
        raise
    finally:
        cpus.release()


def _run(
    resolved: Resolved,
    duration_s: float | None,
    out: Path,
    progress: Callable[[dict[str, Any]], None] | None,
    prefix: str,
    live_port: int | None,
    on_live: Callable[[str], None] | None,
    foxglove: tuple[int, bool] | None,
    on_foxglove: Callable[[str], None] | None,
    record: bool,
    stale: list[str],
    cpu_notes: list[str],
) -> dict[str, Any]:
    config = out / "scenario.json"
    # Every process reads the file back, and refuses it unless its bytes are these.
    config_args = ["--config", str(config), "--config-sha256", write_resolved(config, resolved)]
    host_args = [*config_args, "--prefix", prefix, "--out", str(out), "--duration", str(duration_s if duration_s is not None else math.inf)]
    env = None
    if live_port is not None:
        host_args += ["--drawn"]
        # Through the environment, not the command line (which every user can read in ps).
        env = {"KNEE_LIVE_TOKEN": secrets.token_urlsafe(18)}
    host: _Proc | None = None
    handpiece: _Proc | None = None
    live: _Proc | None = None
    target: _Proc | None = None
    recorder: _Proc | None = None
    recorder_error: str | None = None
    viewer: _Proc | None = None  # the Foxglove viewer (--foxglove)

    def roles() -> tuple[_Proc | None, ...]:
        """The run's processes but the reaper, the host first."""
        return (host, target, handpiece, live, recorder, viewer)

    target_start_ns = 0
    cleanup: str | None = None
    summary = None
    error = None
    interrupted = False
    writers: dict[str, str] = {}  # service → the publisher id of its one writer
    host_event: dict[str, Any] | None = None
    derived: Derived | str | None = None  # what _derive wrote (or why it could not), once it has
    previous_term = signal.signal(signal.SIGTERM, _on_sigterm) if threading.current_thread() is threading.main_thread() else None
    reaper = _Reaper.start(prefix)
    watch = _Watch()
    terminated = False
    try:
        # Readers before writers' first word, writers before their readers: the recorder first
        # (it records every tick and every frame), the live view (hand, constraint) and the
        # handpiece before the host, the host (command) before the target.
        if record:
            recorder, recorder_error = _start_recorder(config_args, prefix, out, None, None)
            if recorder is None:
                # Nothing has moved yet: a run whose recording cannot start would lose all it measures.
                raise RunError(f"{recorder_error}; nothing was started")
            reaper.watch(recorder)
        if foxglove is not None:
            # Foxglove's clients get a process of their own: however many connect, and however
            # slow they read, the file is not theirs to slow.
            viewer, viewer_error = _start_recorder(config_args, prefix, None, foxglove[0], on_foxglove, foxglove[1])
            if viewer is None:
                raise RunError(f"{viewer_error}; nothing was started")
            reaper.watch(viewer)
        if live_port is not None:
            live = reaper.watch(_spawn("live view", "knee_ctl.processes.live", [*config_args, "--prefix", prefix, "--port", str(live_port)], env))
            writers |= _await_ready(live, on_live=on_live)
        if resolved.peripherals.can != "none":
            # Recorded, the handpiece writes no CAN log: can.asc is derived from run.mcap at the end.
            can_log = [] if recorder is not None else ["--out", str(out)]
            handpiece = reaper.watch(_spawn("handpiece", "knee_ctl.processes.handpiece", [*config_args, "--prefix", prefix, *can_log]))
            writers |= _await_ready(handpiece)
        host_args += ["--handpiece-writer", writers.get("handpiece", "none"), "--constraint-writer", writers.get("constraint", "none")]
        host = reaper.watch(_spawn("host", "knee_ctl.processes.host", host_args, env))
        # The host subscribes before the target starts, so the telemetry holds every tick.
        writers |= _await_ready(host)
        # The target stops itself well after the host should have stopped it.
        limit = [] if duration_s is None else ["--max-s", str(duration_s + 30.0)]
        gates = ["--command-writer", writers["command"], "--hand-writer", writers.get("hand", "none"), "--handpiece-writer", writers.get("handpiece", "none")]
        target = reaper.watch(_spawn("target", "knee_ctl.processes.target", [*config_args, "--prefix", prefix, *limit, *gates]))
        _await_ready(target)
        target_start_ns = time.time_ns()  # the run's start on the wall clock: tick 0 follows
        while True:
            try:
                try:
                    msg = host.lines.get(timeout=0.1)
                except queue.Empty:
                    msg = None
                if msg:
                    if "done" in msg:
                        summary = msg["summary"]
                        _release(*roles())  # the run's end: the others follow the target's final state
                    elif "error" in msg:
                        error = error or f"host: {msg['error']}"
                    elif ("t" in msg or "stage" in msg) and progress:
                        progress(msg)
                    if msg.get("stage") == STAGE_STOP:
                        # The end's plotting imports (about 1 s) while the launcher waits on the others.
                        threading.Thread(target=_import_the_end, daemon=True).start()
                    if msg.get("stage") == STAGE_CUT and recorder is not None and derived is None:
                        # The target has stopped, so the recorder is closing run.mcap: derive the
                        # tables here while the host measures the cut (the other core).
                        derived = _derive_once_recorded(recorder, out, resolved.peripherals.can != "none", progress)
                watch.check_stop(host)  # its end is the loop's end, below; a stop is seen here
                for proc in (target, handpiece, live, recorder, viewer, reaper.proc):
                    # The target exits cleanly only on the host's STOP (or its own limit, which the
                    # host reports); the readers follow its final state.
                    clean: bool | Callable[[], bool]
                    if proc is target:
                        # Asked once the check has seen the target's exit, which may come at any
                        # moment of the turn: the host's "stopping" line may trail it in its
                        # pipe, so it is waited for then, once.
                        clean = functools.partial(_stop_asked, host, True)
                    elif proc is not reaper.proc:
                        # A reader follows the target's final state, which the host's stop brings
                        # (before the target's process exits): asked, too, once its exit is seen.
                        clean = functools.partial(_follows_the_stop, host, target)
                    else:
                        clean = False
                    event = watch.check(proc, clean_end_ok=clean)
                    if proc is None or event is None or event["expected"]:
                        continue
                    if proc is target and error is None:
                        error = f"target {event['event']}\n{target.tail()}"
                        _stop(host, 3.0)
                    elif proc is recorder and error is None and proc.popen.poll() == RECORDING_STOPPED:
                        # Its disk filled (or a write failed): the run would go on unrecorded, so it
                        # ends, the robot in the safe state, and the summary says what was lost.
                        error = str(proc.latest.get("error", {}).get("error", "recording stopped"))
                        _release(*roles())
                        host.ask_to_end()
                    elif handpiece is not None and proc is handpiece and error is None and handpiece.popen.poll() is not None:
                        # The target goes safe by itself when the handpiece falls silent; end the run.
                        error = f"handpiece {event['event']}: {_error_line(handpiece)}"
                        _release(*roles())
                        host.ask_to_end()
                # Its last lines (the summary among them) are read from the pipe by a thread, which a
                # loaded VM can hold back past the host's exit: the loop ends once they are all taken.
                if host.popen.poll() is not None and host.lines.empty() and not any(t.is_alive() for t in host.readers):
                    break
            except KeyboardInterrupt as e:
                # Ctrl-C (or SIGTERM) anywhere in a turn: the host is asked to end the run and the
                # loop goes on, so the summary it writes on its way out is still read.
                interrupted = True
                terminated = terminated or isinstance(e, Terminated)
                _release(*roles())
                host.ask_to_end()
    except KeyboardInterrupt as e:
        interrupted = True
        terminated = terminated or isinstance(e, Terminated)
        _release(*roles())
        if host is not None and host.popen.poll() is None:
            host.ask_to_end()
            with contextlib.suppress(subprocess.TimeoutExpired):
                host.popen.wait(10)
    finally:
        if progress and host is not None:
            progress({"stage": "stopping the processes"})
        # A second signal while stopping must not cut the stop short.
        with _signals_held():
            # The host's own end first: a death before the launcher's stop is the run's failure.
            host_event = watch.check(host, follows={TARGET_LOST: "target"})
            if host is not None:
                _stop(host, 5.0)
            # After the host's STOP the target exits by itself, and then the handpiece; give them
            # a moment, then insist. Without a target there is nothing to wait for.
            for proc in (target, handpiece, live, recorder, viewer):
                if proc:
                    try:
                        proc.popen.wait(5.0 if target is not None else 0.5)
                    except subprocess.TimeoutExpired:
                        _stop(proc, 3.0)
            for proc in roles():
                if proc:
                    proc.close()
                    watch.check(proc, clean_end_ok=proc is not host)
            try:
                _native.remove_run_files(prefix)
            except _native.DpmError as e:
                # A reader still attached (a tool, a second live view) keeps the run's files; the
                # next run's start removes them once it is gone. The run itself ended well.
                cleanup = f"the run's shared memory was left: {e}"
            watch.check(reaper.proc)  # before its release: its death in the run is the run's
            reaper.release()
            if previous_term is not None:
                signal.signal(signal.SIGTERM, previous_term)
    if host is None:
        raise RunError(error or "the run was stopped before its processes had started")
    if host_event is not None and not host_event["expected"] and error is None:
        error = f"host {host_event['event']}\n{host.tail()}".rstrip()
    if host.popen.returncode not in (0, None) and error is None:
        error = f"host exited with code {host.popen.returncode}\n{host.tail()}".rstrip()
    if target and target.popen.returncode not in (0, None) and error is None:
        error = f"target exited with code {target.popen.returncode}\n{target.tail()}"
    if handpiece and handpiece.popen.returncode not in (0, None) and error is None:
        error = f"handpiece exited with code {handpiece.popen.returncode}: {_error_line(handpiece)}"
    report = target.latest.get("final_tick") if target is not None else None  # read as they came: _error_line may have taken the queue
    hp_report = (handpiece.latest.get("handpiece") or {}).get("handpiece") if handpiece is not None else None
    can_bus = resolved.peripherals.can != "none"

    def recording(host_summary: dict[str, Any] | None) -> dict[str, Any]:
        """The tables from run.mcap and what the recording lost, channel by channel."""
        nonlocal derived
        if derived is None:
            if progress:
                progress({"stage": STAGE_DERIVE})
            derived = _derive(out, can_bus)
        fields = _recording_fields(out, derived, Published.from_reports(report, host_summary, hp_report), can_bus)
        if (line := loss_line(fields)) is not None:
            print(f"knee-ctl run: {line}", file=sys.stderr, flush=True)
        return fields

    if error or summary is None:
        error = error or ("interrupted before the host wrote a summary" if interrupted else "the host ended without a summary")
        if summary is not None:  # the host's, with what the launcher saw: the run still failed
            summary |= {"process_events": watch.events, "failures": watch.failures or [error.splitlines()[0]]}
            if recorder is not None:
                summary |= recording(summary)
            summary = _complete(out, resolved, summary, recorder is not None, progress)
            error += _write_summary(out, summary)
        elif recorder is not None:
            # The cause: the first end or stop nobody asked for (the rest follow from it).
            error += _salvage(out, (watch.failures or error.splitlines())[0], watch, Published.from_reports(report, None, hp_report))
        raise RunError(error)
    summary["interrupted"] = interrupted
    if terminated:
        summary["terminated"] = True  # by SIGTERM: the CLI exits 143
    summary["target_start_epoch_ns"] = target_start_ns
    if cleanup:
        summary["dpm_cleanup"] = cleanup
    summary["stale_runs_cleaned"] = stale
    if cpu_notes:
        summary["cpu_notes"] = cpu_notes
    if report:
        # The target's own view of its loop: HDR histograms over every tick, and what the OS granted.
        timing = report.get("timing_us") or {}
        summary["target_timing_us"] = {k: {f: v for f, v in d.items() if f != "buckets"} for k, d in timing.items()}
        summary["realtime"] = report.get("realtime")
        if report.get("hands", {}).get("accepted") or report.get("hands", {}).get("rejected"):
            summary["hand_samples"] = report["hands"]  # the simulated operator's (live view)
        if handpiece:
            summary["handpiece_samples"] = report.get("handpiece")  # as the target took them
        # What the target's gates refused (not the run's writers) and host commands lost unseen.
        summary["target_intake"] = report.get("intake")
        if "workpiece" in report or "workpiece_error" in report:
            from knee_ctl.run_folder.workpiece import settle_cut

            # The material model's cut: the host's, or from the file the target wrote, or why not.
            summary["cut"] = settle_cut(summary.get("cut"), report, resolved)
    if live is not None and live.popen.returncode not in (0, None):
        # A reader is optional: its failure is reported, and a good run stays good.
        summary["live_view_exit_code"] = live.popen.returncode
    _recorder_report(summary, recorder, recorder_error)
    if recorder is not None:
        summary.update(recording(summary))
    summary = _complete(out, resolved, summary, recorder is not None, progress)
    if hp_report:
        summary["handpiece"] = hp_report  # the handpiece process's own counts
    summary["process_events"] = watch.events
    if watch.failures:
        summary["failures"] = watch.failures  # the CLI exits 1 and names each
    if note := _write_summary(out, summary):
        raise RunError(f"{(watch.failures or ['the run'])[0]}{note}")
    return dict(summary)


#: The small summary printed when summary.json cannot be written: what the run was and lost.
SMALL_SUMMARY = ("mode", "duration_s", "ticks", "max_penetration_mm", "failures", "recording_complete", "recording_losses", "recorder", "derived_error", "write_error")


def _write_summary(out: Path, summary: dict[str, Any]) -> str:
    """summary.json; when it cannot be written (a full disk), the small summary on stdout as one
    JSON line instead, and the text to add to the run's error line (else "")."""
    try:
        write_atomically(out / "summary.json", lambda tmp: tmp.write_text(json.dumps(summary, indent=2) + "\n"))
    except OSError as e:
        small = {k: summary[k] for k in SMALL_SUMMARY if k in summary} | {"safe_state_entries": (summary.get("safe_state_entries") or [])[-1:]}
        print(json.dumps({"summary": small}), flush=True)
        return f"; summary.json could not be written ({e.strerror or e}): its essentials are printed on stdout"
    return ""


#: How long the host's "stopping the target" line is waited for once the target has ended (s).
STOP_LINE_WAIT_S = 5.0


def _follows_the_stop(host: _Proc, target: _Proc) -> bool:
    """A reader's clean exit is its part in the run's end: the target has ended, or the host
    has said it is stopping it. The target's final state, which the readers follow, comes
    before the target's process exits, whoever ended it (a signal to the target, too), and the
    host's line may trail: both are waited for, up to STOP_LINE_WAIT_S. A reader that exits
    while the target goes on is one nobody asked to end."""
    deadline = time.monotonic() + STOP_LINE_WAIT_S
    while True:
        if target.popen.poll() is not None or STAGE_STOP in host.stages or host.released:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)


def _stop_asked(host: _Proc, target_ended: bool) -> bool:
    """The host has said it is stopping the target. Its line may trail the target's exit: it
    is read from a pipe by a thread, which a loaded VM can hold back for a while (and after the
    host has exited, its last lines are still in the pipe), so it is waited for, up to
    STOP_LINE_WAIT_S. A target that ends before it is one nobody asked to end."""
    deadline = time.monotonic() + (STOP_LINE_WAIT_S if target_ended else 0.0)
    while STAGE_STOP not in host.stages and time.monotonic() < deadline:
        time.sleep(0.01)
    return STAGE_STOP in host.stages or host.released


def _import_the_end() -> None:
    import knee_ctl.run_folder.complete
    import knee_ctl.run_folder.trace_plot  # noqa: F401 (matplotlib's Figure, for xy.png)


def _complete(out: Path, resolved: Resolved, summary: dict[str, Any], recorded: bool, progress: Callable[[dict[str, Any]], None] | None) -> dict[str, Any]:
    """The host's summary with every tick measured from the run's tables, and xy.png (here,
    after the run: the host keeps no telemetry); or, when they cannot be read, why not."""
    from knee_ctl.run_folder.complete import APPROXIMATE, complete_summary

    if progress:
        progress({"stage": STAGE_MEASURE})
    try:
        done = complete_summary(out, resolved, summary, recorded)
    except Exception as e:  # noqa: BLE001 (a recording too damaged to read: the host's counts still stand)
        line = f"{type(e).__name__}: {e}"
        print(f"knee-ctl run: the ticks could not be measured from run.mcap: {line}", file=sys.stderr, flush=True)
        return {k: v for k, v in summary.items() if k != APPROXIMATE} | {"measure_error": line}
    if progress:
        progress({"stage": STAGE_WRITE})
    return done


def _release(*procs: _Proc | None) -> None:
    """The launcher ends the run: the processes' exits from now on are the ones it asked for."""
    for p in procs:
        if p is not None:
            p.released = True


def _salvage(out: Path, cause: str, watch: _Watch, published: Published) -> str:
    """The summary the host did not write, from run.mcap; the line that says so."""
    from knee_ctl.run_folder.salvage import salvage_summary

    try:
        summary = salvage_summary(out, cause, {"process_events": watch.events, "failures": watch.failures}, published)
    except Exception as e:  # noqa: BLE001 (a recording too damaged to read: the error above still stands)
        return f"\nno summary could be built from run.mcap: {type(e).__name__}: {e}"
    return f"\nsummary.json written from run.mcap up to the fault ({summary['duration_s']:.2f} s), marked incomplete"


def _start_recorder(config_args: list[str], prefix: str, out: Path | None, port: int | None, on_live: Callable[[str], None] | None, any_if_taken: bool = False) -> tuple[_Proc | None, str | None]:
    """The recorder (`out`: it writes run.mcap there), or the Foxglove viewer (`out` None: the
    same channels served on `port`; `any_if_taken`: any free one if it is taken): readers of
    the run; one that cannot start is reported."""
    args = [*config_args, "--prefix", prefix] + ([] if out is None else ["--out", str(out)]) + ([] if port is None else ["--foxglove-port", str(port)])
    args += ["--any-port-if-taken"] if any_if_taken else []
    recorder = _spawn("recorder" if out is not None else "foxglove viewer", "knee_ctl.processes.recorder", args)
    try:
        _await_ready(recorder, on_live=on_live)
    except RunError as e:
        _stop(recorder, 2.0)
        recorder.close()
        return None, str(e).splitlines()[0]
    return recorder, None


def _recorder_report(summary: dict[str, Any], recorder: _Proc | None, error: str | None) -> None:
    """What the recorder recorded, or why it did not: a reader's failure keeps a run good."""
    if recorder is not None:
        report = (_last(recorder, "recorder") or {}).get("recorder")
        if report:
            summary["recorder"] = report
        if recorder.popen.returncode not in (0, None):
            error = f"recorder exited with code {recorder.popen.returncode}: {_error_line(recorder)}"
    if error:
        summary["recorder_error"] = error


def _derive(out: Path, can_log: bool) -> Derived | str:
    """The tables and can.asc from run.mcap, here, after the recorder has closed it: in no
    process of the run (none writes files beside the control cycle). Returns what was written,
    or why nothing could be."""
    from knee_ctl.run_folder.derived import derive_run_files

    try:
        return derive_run_files(out, can_log)
    except Exception as e:  # noqa: BLE001 (a damaged recording: the run itself stays good, the summary says why)
        return f"{type(e).__name__}: {e}"


def _recording_fields(out: Path, d: Derived | str, published: Published, can_bus: bool) -> dict[str, Any]:
    """The summary's `derived` (or `derived_error`), `recording_complete` and `recording_losses`;
    when the tables could not be written (a full disk), the losses are read from run.mcap alone."""
    if isinstance(d, str):
        from knee_ctl.run_folder.derived import recording_seen

        try:
            seen, complete = recording_seen(out)
        except Exception as e:  # noqa: BLE001 (no recording to read: nothing shows it whole)
            return {"derived_error": d, "recording_complete": False, "recording_error": f"{type(e).__name__}: {e}"}
        return {"derived_error": d, **recording_losses(seen, published, complete, channels(can_bus))}
    losses = recording_losses(d.seen, published, d.complete, channels(can_bus))
    return {"derived": d.summary() | {"recording_complete": losses["recording_complete"]}, **losses}


#: The recorder's exit code when its recording stopped before the run's end (a full disk).
RECORDING_STOPPED = 8

#: How long the recorder may take to close run.mcap once the target has stopped, s, before the
#: tables wait for the end of the run instead.
RECORDER_CLOSE_S = 3.0


def _derive_once_recorded(recorder: _Proc, out: Path, can_log: bool, progress: Callable[[dict[str, Any]], None] | None) -> Derived | str | None:
    """_derive as soon as the recorder has exited well (it ends at the target's final tick);
    None if it has not within RECORDER_CLOSE_S, or failed: then the end of the run derives."""
    try:
        code = recorder.popen.wait(RECORDER_CLOSE_S)
    except subprocess.TimeoutExpired:
        return None
    if code != 0:
        return None
    if progress:
        progress({"stage": STAGE_DERIVE})
    return _derive(out, can_log)


def _error_line(proc: _Proc) -> str:
    """The process's own error message, else its stderr's tail."""
    msg = _last(proc, "error")
    return str(msg["error"]) if msg else proc.tail()


def _last(proc: _Proc | None, key: str) -> dict[str, Any] | None:
    """The last of the process's JSON lines still unread that holds `key` (the rest are dropped)."""
    found = None
    while proc is not None and not proc.lines.empty():
        msg = proc.lines.get_nowait()
        if key in msg:
            found = msg
    return found
