"""``knee-ctl bench processes``: the roles as processes, measured in real runs.

- **Dead-man in real time.** A run whose scripted handle releases the dead-man; from the
  release frame's arrival at the handpiece process (its CAN log's stamp, on the handpiece's
  clock, which follows the target's) to the target's first safe tick (its telemetry), in
  ticks and ms. The lockstep test pins the same figure exactly on simulated time; here it is
  a distribution over runs, with the VM's stalls in it.
- **The live view under load.** Two runs with ``--live``: one with no page, one with many
  stream connections opened with no token (a page or a script that reads
  ``/api/stream``: each is refused, 403, or beyond the server's cap, 503); the host's cycle count, its compute p99 and the safe-state entries of
  each, side by side. The live view is its own process, so the connections should cost the
  host nothing; the first run is the baseline.
- **The recorder's cost.** Runs without the recorder and with it (writing run.mcap and
  serving Foxglove), alternated, in one bench run: the target's tick lateness p99 and the
  host's cycle compute p99 of each, and what the recorder wrote.
"""

from __future__ import annotations

import json
import selectors
import socket
import threading
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import dist_us
from knee_ctl.config import scenario
from knee_ctl.peripherals import frames
from knee_ctl.peripherals.can_log import read_can_log
from knee_ctl.processes.launcher import run as launch
from knee_ctl.run_folder.read import RunFolder
from knee_ctl.wire.messages import COL, SAFE_CAUSES, STATE

RELEASE_S = 1.5
RUNS, RUNS_QUICK = 5, 1
LIVE_S, LIVE_S_QUICK = 10.0, 3.0
CONNECTIONS, CONNECTIONS_QUICK = 200, 50


def _deadman_once(out: Path) -> float:
    """One run: seconds from the release frame reaching the handpiece to the safe state."""
    r = scenario.load(overrides={"peripherals": {"deadman": [[0.0, True], [RELEASE_S, False]]}})
    launch(r, RELEASE_S + 0.5, out)
    released = [m.timestamp for m in read_can_log(out / "can.asc") if (f := frames.decode(m)) is not None and f.name == frames.HANDLE_STATUS and not f.signals["deadman_pressed"]]
    tel = RunFolder.load(out).telemetry
    t = tel[:, COL["time_s"]]
    safe = (tel[:, COL["flags"]].astype(np.int64) & STATE["SAFE"]) != 0
    cause = tel[:, COL["safe_cause"]].astype(int)
    after = np.flatnonzero(safe & (t >= released[0] - 0.05) & (cause == SAFE_CAUSES.index("deadman")))
    return float(t[after[0]] - released[0])


def _connect_streams(port: int, n: int, stop: threading.Event) -> dict[str, int]:
    """`n` stream connections with no token, read until `stop`; returns what they got."""
    sel = selectors.DefaultSelector()
    socks: dict[int, socket.socket] = {}
    got = {"opened": 0, "bytes": 0, "refused": 0}
    for _ in range(n):
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=2)
        except OSError:
            got["refused"] += 1
            continue
        s.sendall(f"GET /api/stream HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
        socks[s.fileno()] = s
        got["opened"] += 1
    while not stop.is_set():
        for key, _ in sel.select(timeout=0.1):
            s = socks[key.fd]
            try:
                data = s.recv(65536)
            except OSError:
                data = b""
            if not data:
                sel.unregister(s)
                s.close()
                del socks[key.fd]
            got["bytes"] += len(data)
    for s in socks.values():
        s.close()
    return got


def _live_once(out: Path, duration_s: float, connections: int) -> dict[str, Any]:
    urls: list[str] = []
    seen = threading.Event()

    def on_live(url: str) -> None:
        urls.append(url)
        seen.set()

    stop = threading.Event()
    load: dict[str, int] = {}

    def streams() -> None:
        if seen.wait(60):
            port = int(urls[0].split(":")[2].split("/")[0])
            load.update(_connect_streams(port, connections, stop))

    t = threading.Thread(target=streams, daemon=True)
    if connections:
        t.start()
    summary = launch(scenario.load(), duration_s, out, live_port=0, on_live=on_live)
    stop.set()
    if connections:
        t.join(10)
    entries = [e["cause"] for e in summary["safe_state_entries"]]
    return {
        "connections": connections,
        "streams": load,
        "host_cycles": summary["host_cycles"],
        "host_compute_us": summary["host_compute_us"],
        "safe_state_entries": entries,
        "missed_host_cycles": summary["missed_host_cycles"],
    }


def _recorder_once(out: Path, duration_s: float, record: bool) -> dict[str, Any]:
    summary = launch(scenario.load(), duration_s, out, record=record, foxglove_port=0 if record else None)
    return {
        "recorder": record,
        "tick_lateness_us": summary["tick_lateness_us"],
        "host_compute_us": summary["host_compute_us"],
        "host_cycles": summary["host_cycles"],
        "overruns": summary["overruns"],
        "recorded": summary.get("recorder"),
        "mcap_bytes": (out / "run.mcap").stat().st_size if record else 0,
    }


def recorder_cost(out: Path, duration_s: float, pairs: int) -> dict[str, Any]:
    runs = [_recorder_once(out / "processes" / f"recorder{i}_{int(rec)}", duration_s, rec) for i in range(pairs) for rec in (False, True)]

    def med(record: bool, key: str, field: str) -> float:
        return float(np.median([r[key][field] for r in runs if r["recorder"] == record]))

    return {
        "duration_s": duration_s,
        "runs": runs,
        "without": {"tick_lateness_p99_us": med(False, "tick_lateness_us", "p99"), "host_compute_p99_us": med(False, "host_compute_us", "p99")},
        "with": {"tick_lateness_p99_us": med(True, "tick_lateness_us", "p99"), "host_compute_p99_us": med(True, "host_compute_us", "p99")},
    }


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    n = RUNS_QUICK if quick else RUNS
    latencies = [_deadman_once(out / "processes" / f"deadman{i}") for i in range(n)]
    ts2 = scenario.load().rates.ts2_s
    duration = LIVE_S_QUICK if quick else LIVE_S
    baseline = _live_once(out / "processes" / "live_idle", duration, 0)
    loaded = _live_once(out / "processes" / "live_loaded", duration, CONNECTIONS_QUICK if quick else CONNECTIONS)
    result = {
        "deadman": {
            "runs": n,
            "frame_to_safe_us": dist_us(np.array(latencies) * 1e6),
            "frame_to_safe_ticks": [round(x / ts2, 2) for x in latencies],
            "ts2_us": ts2 * 1e6,
        },
        "live_load": {
            "duration_s": duration,
            "baseline": baseline,
            "loaded": loaded,
            "ratio_cycles": round(loaded["host_cycles"] / max(1, baseline["host_cycles"]), 4),
            "ratio_compute_p99": round(loaded["host_compute_us"]["p99"] / baseline["host_compute_us"]["p99"], 3),
        },
    }
    result["recorder_cost"] = recorder_cost(out, LIVE_S_QUICK if quick else LIVE_S, 1 if quick else 3)
    (out / "processes.json").write_text(json.dumps(result, indent=1) + "\n")
    return result
