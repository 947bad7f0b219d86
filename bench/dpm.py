"""``knee-ctl bench dpm``: one-way host → target latency through the DPM, against what a
Python user would otherwise use: ``multiprocessing.shared_memory`` with a sequence lock, and
a UNIX-domain datagram socket. The sender is Python in every case (the host's language);
each receiver is its own process. Also the age of the command in force in a real run.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import dist_us
from knee_ctl import _native
from knee_ctl.wire.messages import COL, COMMAND_FIELDS

N = 3000
INTERVAL_S = 0.0005
_STAMP = COMMAND_FIELDS.index("state_tick")


def _spawn_receiver(kind: str, name: str, out: Path) -> subprocess.Popen:
    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "bench.dpm", kind, name, str(out)], stdout=subprocess.PIPE, text=True, env=env)
    line = p.stdout.readline()  # type: ignore[union-attr]
    if "ready" not in line:
        p.kill()
        raise RuntimeError(f"{kind} receiver did not start: {line!r}")
    return p


def _pace(i: int, t0: float) -> None:
    target = t0 + i * INTERVAL_S
    while time.perf_counter() < target:
        pass


def _knee(tmp: Path) -> np.ndarray:
    prefix = f"bench-dpm-{os.getpid()}"
    out = tmp / "knee.npy"
    p = _spawn_receiver("knee", prefix, out)
    port = _native.CommandPort(prefix, "bench-sender")
    v = np.zeros(len(COMMAND_FIELDS))
    time.sleep(0.05)
    t0 = time.perf_counter()
    for i in range(N):
        _pace(i, t0)
        v[_STAMP] = time.monotonic_ns()
        port.publish(v)
    p.wait(30)
    del port
    _native.remove_run_files(prefix)
    return np.load(out)


def _uds(tmp: Path) -> np.ndarray:
    path = str(tmp / "uds.sock")
    out = tmp / "uds.npy"
    p = _spawn_receiver("uds", path, out)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    payload = bytearray(376)  # the size of a Command
    t0 = time.perf_counter()
    for i in range(N):
        _pace(i, t0)
        struct.pack_into("<Q", payload, 0, time.monotonic_ns())
        s.sendto(payload, path)
    s.close()
    p.wait(30)
    return np.load(out)


def _seqlock(tmp: Path) -> np.ndarray:
    shm = shared_memory.SharedMemory(create=True, size=8 + 376)
    out = tmp / "shm.npy"
    try:
        p = _spawn_receiver("shm", shm.name, out)
        buf = shm.buf
        seq = 0
        t0 = time.perf_counter()
        for i in range(N):
            _pace(i, t0)
            seq += 1
            struct.pack_into("<Q", buf, 0, 2 * seq - 1)  # odd: writing
            struct.pack_into("<Q", buf, 8, time.monotonic_ns())
            struct.pack_into("<Q", buf, 0, 2 * seq)  # even: done
        p.wait(30)
        return np.load(out)
    finally:
        shm.close()
        shm.unlink()


def _command_age() -> dict[str, Any]:
    """The age of the command in force at each tick of a real 3 s run: tick time minus the
    time of the state the command was computed from."""
    from knee_ctl.processes.launcher import run as run_real
    from knee_ctl.config.scenario import load

    resolved = load()
    with tempfile.TemporaryDirectory() as d:
        run_real(resolved, 3.0, Path(d))
        tel = np.load(Path(d) / "telemetry.npz")["data"]
    ok = tel[:, COL["cmd_seq"]] > 0
    age_us = (tel[ok, COL["tick"]] - tel[ok, COL["cmd_state_tick"]]) * resolved.rates.ts2_s * 1e6
    d = dist_us(age_us)
    d["bound_us"] = round((resolved.rates.ts1_s + resolved.rates.ts2_s) * 1e6, 1)
    d["over_bound"] = int(np.sum(age_us > d["bound_us"] + 1e-6))
    return d


def _pin(cpu: int) -> None:
    if (os.cpu_count() or 1) > 1:
        os.sched_setaffinity(0, {cpu % (os.cpu_count() or 1)})


def run(out: Path) -> dict[str, Any]:
    # Sender and receivers on different CPUs, the same for all three.
    before = os.sched_getaffinity(0)
    _pin(0)
    try:
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            knee = _knee(tmp) / 1e3
            uds = _uds(tmp) / 1e3
            shm = _seqlock(tmp) / 1e3
    finally:
        os.sched_setaffinity(0, before)
    res = {"knee": dist_us(knee), "uds": dist_us(uds), "shm_seqlock": dist_us(shm)}
    res["ratio_uds_p50"] = round(res["uds"]["p50"] / res["knee"]["p50"], 2)
    res["ratio_shm_p50"] = round(res["shm_seqlock"]["p50"] / res["knee"]["p50"], 2)
    res["command_age"] = _command_age()
    res["sent"] = N
    return res


def _receive(kind: str, name: str, out: str) -> None:
    _pin(1)
    lat: list[float] = []
    if kind == "knee":
        arr = _native.bench_dpm_receive(name, N, 30.0)
        np.save(out, arr)
        return
    if kind == "uds":
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(name)
        s.settimeout(10.0)
        print(json.dumps({"ready": True}), flush=True)
        try:
            while len(lat) < N:
                data = s.recv(1024)
                lat.append(time.monotonic_ns() - struct.unpack_from("<Q", data, 0)[0])
        except TimeoutError:
            pass
        s.close()
    else:
        shm = shared_memory.SharedMemory(name=name)
        # Python < 3.13 would unlink the writer's segment when this reader exits.
        from multiprocessing import resource_tracker

        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
        buf = shm.buf
        print(json.dumps({"ready": True}), flush=True)
        last = 0
        end = time.monotonic() + 30.0
        while len(lat) < N and time.monotonic() < end:
            s1 = struct.unpack_from("<Q", buf, 0)[0]
            if s1 == last or s1 & 1:
                continue
            stamp = struct.unpack_from("<Q", buf, 8)[0]
            if struct.unpack_from("<Q", buf, 0)[0] != s1:
                continue  # torn: the writer moved on while we read
            lat.append(time.monotonic_ns() - stamp)
            last = s1
        del buf
        shm.close()
    np.save(out, np.array(lat, dtype=float))


if __name__ == "__main__":
    _receive(sys.argv[1], sys.argv[2], sys.argv[3])
