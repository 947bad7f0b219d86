"""Where the processes other than the host and the target run.

The host's cycle owns its CPU (``realtime.host_cpu``) and the target its own, under SCHED_FIFO
(``realtime.target_cpu``). The other roles — the handpiece, the recorder and the live view — keep off the
host's CPU, so no reader and no page can take time from the interpreter; on the target's CPU
the target's real-time priority puts them behind every tick.
"""

from __future__ import annotations

import os
import sys


def keep_off_the_host_cpu(role: str, host_cpu: int | None) -> None:
    """Moves this process off `host_cpu` (None: the host is not pinned, nothing to keep off)."""
    cpus = os.sched_getaffinity(0)
    if host_cpu is None or cpus == {host_cpu} or host_cpu not in cpus:
        return
    try:
        os.sched_setaffinity(0, cpus - {host_cpu})
    except OSError as e:
        print(f"knee-ctl {role}: warning: keeping off the host's CPU {host_cpu} refused ({e.strerror})", file=sys.stderr, flush=True)
