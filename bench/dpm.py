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

#: Messages sent per transport (and the quick run's); the real run's length for the command age.
N, N_QUICK = 3000, 1000
RUN_S, RUN_QUICK_S = 3.0, 1.0
INTERVAL_S = 0.0005
_STAMP = COMMAND_FIELDS.index("state_tick")


def _spawn_receiver(kind: str, name: str, out: Path, n: int) -> subprocess.Popen[str]:
    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "bench.dpm", kind, name, str(out), str(n)], stdout=subprocess.PIPE, text=True, env=env)
    line = p.stdout.readline()  # type: ignore[union-attr]
    if "ready" not in line:
        p.kill()
        raise RuntimeError(f"{kind} receiver did not start: {line!r}")
    return p


def _pace(i: int, t0: float) -> None:
    target = t0 + i * INTERVAL_S
    while time.perf_counter() < target:
        pass


def _knee(tmp: Path, n: int) -> np.ndarray:
    prefix = f"bench-dpm-{os.getpid()}"
    out = tmp / "knee.npy"
    p = _spawn_receiver("knee", prefix, out, n)
    port = _native.CommandPort(prefix, "bench-sender")
    v = np.zeros(len(COMMAND_FIELDS))
    time.sleep(0.05)
    t0 = time.perf_counter()
    for i in range(n):
        _pace(i, t0)
        v[_STAMP] = time.monotonic_ns()
        port.publish(v)
    p.wait(30)
    del port
    _native.remove_run_files(prefix)
    return np.load(out)


def _uds(tmp: Path, n: int) -> np.ndarray:
    path = str(tmp / "uds.sock")
    out = tmp / "uds.npy"
    p = _spawn_receiver("uds", path, out, n)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    payload = bytearray(376)  # the size of a Command
    t0 = time.perf_counter()
    for i in range(n):
        _pace(i, t0)
        struct.pack_into("<Q", payload, 0, time.monotonic_ns())
        s.sendto(payload, path)
    s.close()
    p.wait(30)
    return np.load(out)


def _seqlock(tmp: Path, n: int) -> np.ndarray:
    shm = shared_memory.SharedMemory(create=True, size=8 + 376)
    out = tmp / "shm.npy"
    try:
        p = _spawn_receiver("shm", shm.name, out, n)
        buf = _buffer(shm)
        t0 = time.perf_counter()
        for seq in range(1, n + 1):
            _pace(seq - 1, t0)
            struct.pack_into("<Q", buf, 0, 2 * seq - 1)  # odd: writing
            struct.pack_into("<Q", buf, 8, time.monotonic_ns())
            struct.pack_into("<Q", buf, 0, 2 * seq)  # even: done
        p.wait(30)
        return np.load(out)
    finally:
        shm.close()
        shm.unlink()


def _buffer(shm: shared_memory.SharedMemory) -> memoryview:
    buf = shm.buf
    if buf is None:  # only once closed
        raise RuntimeError(f"shared memory {shm.name}: closed")
    return buf


def _command_age(run_s: float) -> dict[str, Any]:
    """The age of the command in force at each tick of a real run: tick time minus the time
    of the state the command was computed from."""
    from knee_ctl.config.scenario import load
    from knee_ctl.processes.launcher import run as run_real

    resolved = load()
    with tempfile.TemporaryDirectory() as tmp:
        run_real(resolved, run_s, Path(tmp))
        tel = np.load(Path(tmp) / "telemetry.npz")["data"]
    ok = tel[:, COL["cmd_seq"]] > 0
    age_us = (tel[ok, COL["tick"]] - tel[ok, COL["cmd_state_tick"]]) * resolved.rates.ts2_s * 1e6
    d = dist_us(age_us)
    d["bound_us"] = round((resolved.rates.ts1_s + resolved.rates.ts2_s) * 1e6, 1)
    d["over_bound"] = int(np.sum(age_us > d["bound_us"] + 1e-6))
    return d


def _pin(cpu: int) -> None:
    if (os.cpu_count() or 1) > 1:
        os.sched_setaffinity(0, {cpu % (os.cpu_count() or 1)})


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    n, run_s = (N_QUICK, RUN_QUICK_S) if quick else (N, RUN_S)
    # Sender and receivers on different CPUs, the same for all three.
    before = os.sched_getaffinity(0)
    _pin(0)
    try:
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            knee = _knee(tmp, n) / 1e3
            uds = _uds(tmp, n) / 1e3
            shm = _seqlock(tmp, n) / 1e3
    finally:
        os.sched_setaffinity(0, before)
    res: dict[str, Any] = {"knee": dist_us(knee), "uds": dist_us(uds), "shm_seqlock": dist_us(shm)}
    # Three significant digits: a ratio far from 1 (a loaded machine's) must not round to 0.
    res["ratio_uds_p50"] = float(f"{res['uds']['p50'] / res['knee']['p50']:.3g}")
    res["ratio_shm_p50"] = float(f"{res['shm_seqlock']['p50'] / res['knee']['p50']:.3g}")
    res["command_age"] = _command_age(run_s)
    res["sent"] = n
    return res


def _receive_s(n: int) -> float:
    """How long a receiver waits: the sender's n messages, and slack for its start. A receiver
    descheduled while messages come in misses some (each transport keeps only the latest), so
    waiting for n could wait for ever."""
    return n * INTERVAL_S + 2.0


def _receive(kind: str, name: str, out: str, n: int) -> None:
    _pin(1)
    lat: list[float] = []
    if kind == "knee":
        arr = _native.bench_dpm_receive(name, n, _receive_s(n))
        np.save(out, arr)
        return
    if kind == "uds":
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(name)
        s.settimeout(10.0)
        print(json.dumps({"ready": True}), flush=True)
        try:
            while len(lat) < n:
                data = s.recv(1024)
                lat.append(time.monotonic_ns() - struct.unpack_from("<Q", data, 0)[0])
        except TimeoutError:
            pass
        s.close()
    else:
        shm = shared_memory.SharedMemory(name=name)
        # Python < 3.13 would unlink the writer's segment when this reader exits.
        from multiprocessing import resource_tracker

        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]  # the private name the tracker registered
        buf = _buffer(shm)
        print(json.dumps({"ready": True}), flush=True)
        last = 0
        end = time.monotonic() + _receive_s(n)
        while time.monotonic() < end:
            s1 = struct.unpack_from("<Q", buf, 0)[0]
            if s1 == last or s1 & 1:
                continue
            stamp = struct.unpack_from("<Q", buf, 8)[0]
            if struct.unpack_from("<Q", buf, 0)[0] != s1:
                continue  # torn: the writer moved on while we read
            lat.append(time.monotonic_ns() - stamp)
            last = s1
            if s1 == 2 * n:
                break  # the writer's last message: those missed (overwritten unread) will not come
        del buf
        shm.close()
    np.save(out, np.array(lat, dtype=float))


if __name__ == "__main__":
    _receive(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))
