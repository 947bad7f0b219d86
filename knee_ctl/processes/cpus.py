"""Where the processes other than the host and the target run.

The host's cycle owns its CPU (``realtime.host_cpu``) and the target its own, under SCHED_FIFO
(``realtime.target_cpu``). The other roles — the handpiece, the recorder and the live view — keep off the
host's CPU, so no reader and no page can take time from the interpreter; on the target's CPU
the target's real-time priority puts them behind every tick.

Two runs at once must not pin their target loops to one CPU: the launcher claims each CPU it
pins with a lock file (``claim_cpus``), held for the run.
"""

from __future__ import annotations

import fcntl
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import IO

log = logging.getLogger(__name__)


def keep_off_the_host_cpu(role: str, host_cpu: int | None) -> None:
    """Moves this process off `host_cpu` (None: the host is not pinned, nothing to keep off)."""
    cpus = os.sched_getaffinity(0)
    if host_cpu is None or cpus == {host_cpu} or host_cpu not in cpus:
        return
    try:
        os.sched_setaffinity(0, cpus - {host_cpu})
    except OSError as e:
        log.warning("keeping off the host's CPU %s refused (%s)", host_cpu, e.strerror)


class CpuHeld(RuntimeError):
    """The CPU a run needs is another run's; the message names it and the fix."""


def _lock_dir() -> Path:
    """The user's own folder for the CPU locks (runs of other users do not see them: a
    shared folder would let anyone hold every CPU by planting its files)."""
    base = Path(os.environ.get("XDG_RUNTIME_DIR") or f"/dev/shm/knee-ctl-{os.getuid()}")
    d = base / "knee-ctl-cpus" if os.environ.get("XDG_RUNTIME_DIR") else base
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = d.stat()
    if st.st_uid != os.getuid() or st.st_mode & 0o022:
        raise CpuHeld(f"{d}: the CPU locks' folder is not this user's own (owner {st.st_uid}, mode {st.st_mode & 0o777:o}); remove it")
    return d


@dataclass
class CpuClaim:
    """A run's hold on the CPUs it pins its loops to: an flock on one file per CPU, held by the
    launcher for the whole run and released by the kernel however it ends."""

    files: list[IO[str]]
    notes: list[str]

    def release(self) -> None:
        for f in self.files:
            f.close()
        self.files = []


def _try(d: Path, cpu: int, who: str) -> IO[str] | None:
    f = open(os.open(d / f"cpu{cpu}.lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600), "r+")  # noqa: SIM115 (held for the run)
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        return None
    f.seek(0)
    f.truncate()
    f.write(who)
    f.flush()
    return f


def _holder(d: Path, cpu: int) -> str:
    try:
        return (d / f"cpu{cpu}.lock").read_text().strip() or "another knee-ctl run"
    except OSError:
        return "another knee-ctl run"


def claim_cpus(target_cpu: int | None, host_cpu: int | None, who: str) -> tuple[int | None, CpuClaim]:
    """Claims the target's and the host's CPUs for a run (`who`: the run, for another run's
    message). A target CPU another run holds is swapped for a free one that is not the host's,
    with a note; with none free the run is refused (two loops on one CPU at real-time
    priority miss each other's deadlines). The host's CPU is shared with a note, not refused:
    its loop is not real-time. Returns the target's CPU and the claim."""
    claim = CpuClaim([], [])
    if target_cpu is None and host_cpu is None:
        return None, claim
    d = _lock_dir()
    if target_cpu is not None:
        f = _try(d, target_cpu, who)
        if f is None:
            holder = _holder(d, target_cpu)
            free = [c for c in sorted(os.sched_getaffinity(0)) if c not in (target_cpu, host_cpu)]
            for c in free:
                f = _try(d, c, who)
                if f is not None:
                    claim.notes.append(f"realtime.target_cpu: CPU {target_cpu} is held by {holder}; the target runs on CPU {c} instead")
                    target_cpu = c
                    break
            if f is None:
                claim.release()
                raise CpuHeld(
                    f"realtime.target_cpu: CPU {target_cpu} is held by {holder}, and no other CPU is free for the target's real-time loop; "
                    "wait for that run to end, or give realtime.target_cpu a CPU no run holds"
                )
        claim.files.append(f)
    if host_cpu is not None and host_cpu != target_cpu:
        f = _try(d, host_cpu, who)
        if f is None:
            claim.notes.append(f"realtime.host_cpu: CPU {host_cpu} is shared with {_holder(d, host_cpu)}; the host's cycles may come late")
        else:
            claim.files.append(f)
    return target_cpu, claim
