"""Scenario sweeps (``knee-ctl sweep``): a grid of lockstep runs in parallel.

A grid maps dotted paths into the scenario TOML (``"rates.ts1_ms"``, ``"strategy.kp_boundary"``,
``"hand.force_n"``) to lists of values; every combination (the Cartesian product, in the grid's
key order) is one case. Each case is the base scenario with its values set, resolved and
validated by :func:`knee_ctl.config.scenario.resolve` — all of them before any runs, so a bad key
or value stops the sweep at the edge with the key and case named — and then run by
:func:`knee_ctl.processes.lockstep.run_sim` into ``out_dir/caseNNN``, on a local process pool or, with
``scheduler="tcp://host:port"``, on an existing Dask cluster. A row per case holds the grid
values and, from its ``summary.json``, ``max_penetration_mm``, the penetration's 99th percentile,
the speed and the hand's force along the boundary, ``mean_free_zone_speed_mm_s``,
``safe_state_causes`` (the causes of ``safe_state_entries``, in order) and
``real_time_factor``, with ``run_dir``, ``recording`` (the case's run.mcap), ``error`` (None, or why the run failed; the other
cases go on) and ``warnings`` (the scenario's eq. 4.50/4.51 gain warnings);
``out_dir/sweep.json`` and ``out_dir/sweep.csv`` hold them all. A grid over ``seed`` also gets
``over_seeds`` in sweep.json: the cases that differ only in their seed, taken together.

The local pool starts its workers with ``spawn``, so a script that calls :func:`sweep` must
guard its top level with ``if __name__ == "__main__":`` (the ``knee-ctl`` command and pytest
do).

Sweeps run without the CAN handpiece unless asked (``can="none"`` sets ``peripherals.can``,
as the lockstep benchmark of docs/benchmarks.md does, unless the grid sets it): python-can in every host cycle
costs more than the rest of a lockstep run.

With Dask, the client resolves every case and sends the resolved scenario (plain data) to
the workers; the workers need the same knee-ctl installed and must see ``out_dir`` (a shared
file system, or the same machine) — the rows come back to the client, which writes the
results.
"""

from __future__ import annotations

import copy
import csv
import itertools
import json
import math
import multiprocessing
import os
import re
import time
import tomllib
import uuid
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from knee_ctl.config import input_bounds as lim
from knee_ctl.config.errors import problems_of
from knee_ctl.config.scenario import Resolved, ScenarioError, default_scenario_text, resolve

#: The summary.json fields each row takes (and the row's name for them).
SUMMARY_FIELDS = (
    "max_penetration_mm",
    "p99_boundary_penetration_mm",
    "boundary_speed_mm_s",
    "boundary_hand_force_n",
    "mean_free_zone_speed_mm_s",
    "safe_state_causes",
    "real_time_factor",
)
#: With [registration], each row's registration figures too (their summary keys, prefixed).
REGISTRATION_FIELDS = ("passed", "points", "fit_rms_mm", "checkpoint_mm", "tre_max_mm", "tre_rms_mm")
MAX_CASES = 10000
_KEY = re.compile(r"^[A-Za-z0-9_-]+(\.[A-Za-z0-9_-]+)*$")  # TOML bare keys
_ADDRESS = re.compile(r"^[a-z][a-z0-9+]*://\[?[A-Za-z0-9_.:-]+\]?:\d{1,5}$")

Progress = Callable[[int, int, dict[str, Any]], None]


class SweepError(ValueError):
    """A sweep cannot start: a bad grid key, value, case or option (the message names it;
    ``option`` is the argument at fault: grid, scenario, duration, workers, scheduler, out)."""

    def __init__(self, message: str, option: str = "grid"):
        super().__init__(message)
        self.option = option


class SweepRunError(SweepError):
    """A sweep started but could not finish (scheduler unreachable, a worker died)."""


# ---------------------------------------------------------------------------------------
# The grid


def parse_value(text: str) -> Any:
    """One grid value from the command line: a TOML literal (``5``, ``2.5``, ``true``,
    ``"x"``, ``[1350, 1350, 40000]``), else the text itself as a string."""
    t = text.strip()
    if not t:
        raise SweepError("empty value")
    try:
        lim.toml_depth(t, lim.TOML_MAX_DEPTH, repr(t))
        return tomllib.loads(f"v = {t}")["v"]
    except lim.InputError as e:
        raise SweepError(str(e)) from None
    except tomllib.TOMLDecodeError:
        if any(c in t for c in "[]{}\"'="):
            raise SweepError(f"{t!r} is not a TOML value") from None
        return t


def split_values(text: str) -> list[str]:
    """Splits ``V1,V2,...`` at the commas outside brackets and quotes."""
    parts: list[str] = []
    cur: list[str] = []
    depth, quote = 0, ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def parse_grid_arg(text: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2,...`` → (key, values)."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SweepError(f"{text!r}: give KEY=V1,V2,... (e.g. rates.ts1_ms=5,10)")
    if not _KEY.match(key):
        raise SweepError(f"{key!r}: a grid key is a dotted path into the scenario TOML, e.g. hand.force_n")
    try:
        values = [parse_value(v) for v in split_values(rest)]
    except SweepError as e:
        raise SweepError(f"{key}: {e}") from None
    return key, values


def check_grid(grid: Any) -> dict[str, list[Any]]:
    if not isinstance(grid, dict) or not grid:
        raise SweepError("grid: give at least one key with a list of values, e.g. {'hand.force_n': [5, 10]}")
    out: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if not isinstance(key, str) or not _KEY.match(key):
            raise SweepError(f"grid key {key!r}: must be a dotted path into the scenario TOML, e.g. hand.force_n")
        if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
            raise SweepError(f"grid key {key!r}: give a list of values, not {values!r}")
        values = list(values)
        if not values:
            raise SweepError(f"grid key {key!r}: the list of values is empty")
        out[key] = values
    n = math.prod(len(v) for v in out.values())
    if n > MAX_CASES:
        raise SweepError(f"grid: {n} cases is more than {MAX_CASES}; sweep a smaller grid")
    return out


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Sets ``data[a][b]... = value`` for the key ``a.b...``, creating missing tables."""
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif not isinstance(nxt, dict):
            raise SweepError(f"grid key {key!r}: {'.'.join(parts[: i + 1])} is a value in the scenario, not a table")
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


def _has(data: dict[str, Any], key: str) -> bool:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def load_base(base: str | Path | None) -> tuple[dict[str, Any], Path, str]:
    """(TOML data, base folder for relative paths, name) of the base scenario."""
    if base is None:
        return tomllib.loads(default_scenario_text()), Path.cwd(), "built-in default scenario"
    from knee_ctl.config.load import parse, read_scenario_text

    p = Path(base)
    try:  # the same bounds as every scenario (knee_ctl.config.input_bounds)
        return parse(read_scenario_text(p), f"scenario file {p}"), p.parent, str(p)
    except ScenarioError as e:
        raise SweepError(str(e), "scenario") from None


def _label(values: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v, default=str)}" for k, v in values.items())


def prepare(base: str | Path | None, grid: dict[str, list[Any]], can: str | None = "none") -> list[tuple[dict[str, Any], Resolved]]:
    """Every case as (grid values, resolved scenario), all validated; SweepError names the
    first bad key or case."""
    grid = check_grid(grid)
    data, base_dir, origin = load_base(base)
    if can is not None and "peripherals.can" not in grid:
        set_dotted(data, "peripherals.can", can)
    # A key the base does not hold must still be a scenario field: try it alone first, so
    # an unknown one is named as such rather than as a failing case.
    for key, key_values in grid.items():
        trial = copy.deepcopy(data)
        set_dotted(trial, key, key_values[0])  # names a key that runs into a value
        if _has(data, key):
            continue
        try:
            resolve(trial, base_dir)
        except ScenarioError as e:
            if "unknown field" in str(e):
                raise SweepError(f"grid key {key!r}: not a scenario field ({e})") from None
    cases: list[tuple[dict[str, Any], Resolved]] = []
    keys = list(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        values = dict(zip(keys, combo, strict=True))
        d = copy.deepcopy(data)
        for k, v in values.items():
            set_dotted(d, k, v)
        try:
            resolved = resolve(d, base_dir)
        except ScenarioError as e:
            try:
                resolve(copy.deepcopy(data), base_dir)
            except ScenarioError as base_e:
                # A problem of the base that the case still has is the base's fault, whatever
                # the grid says (the grid may add others, such as a table it half fills).
                kept = [q for q in problems_of(e) if q in set(problems_of(base_e))]
                if kept:
                    raise SweepError(f"{origin}: {'; '.join(kept)}", "scenario") from None
            raise SweepError(f"case {len(cases)} ({_label(values)}): {e}") from None
        cases.append((values, resolved))
    return cases


# ---------------------------------------------------------------------------------------
# Running


def run_case(index: int, values: dict[str, Any], resolved: Resolved, duration_s: float, case_dir: str) -> dict[str, Any]:
    """One case (in a worker process): run, and the row from its summary. An error in the
    run is the row's ``error`` (the other cases go on)."""
    from knee_ctl.processes.lockstep import run_sim
    from knee_ctl.recording.mcap_writer import FILE_NAME as RECORDING_NAME

    row: dict[str, Any] = {"case": index, **values, "warnings": list(resolved.warnings)}
    try:
        summary = run_sim(resolved, duration_s, Path(case_dir))
    except Exception as e:  # noqa: BLE001 (any failure is reported in the row; the sweep goes on)
        row.update(dict.fromkeys(SUMMARY_FIELDS))
        row.update(run_dir=case_dir, recording=None, error=f"{type(e).__name__}: {e}")
        return row
    row.update({k: summary[k] for k in SUMMARY_FIELDS if k in summary})
    if "registration" in summary:
        row.update({f"registration_{k}": summary["registration"].get(k) for k in REGISTRATION_FIELDS})
    row.update(
        safe_state_causes=[s["cause"] for s in summary["safe_state_entries"]],
        run_dir=case_dir,
        recording=str(Path(case_dir) / RECORDING_NAME),  # the case's own run.mcap
        error=None,
    )
    return row


def _check_run_args(duration_s: Any, workers: Any, scheduler: Any) -> None:
    if duration_s is not None and (isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (math.isfinite(duration_s) and 0 < duration_s < 1e6)):
        raise SweepError(f"duration_s = {duration_s!r}: give a positive number of seconds", "duration")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SweepError(f"workers = {workers!r}: give a whole number of processes, at least 1", "workers")
    if scheduler is not None and (not isinstance(scheduler, str) or not _ADDRESS.match(scheduler)):
        raise SweepError(f"scheduler = {scheduler!r}: give a Dask scheduler address like tcp://127.0.0.1:8786", "scheduler")


def _local(jobs: list[tuple], workers: int | None, on_row: Callable[[dict[str, Any]], None]) -> None:
    n = workers or os.cpu_count() or 1
    # spawn: the workers start clean (no forked threads of rich, matplotlib or a Dask client).
    with ProcessPoolExecutor(max_workers=min(n, len(jobs)), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(run_case, *job) for job in jobs]
        try:
            for fut in as_completed(futures):
                on_row(fut.result())
        except BrokenProcessPool as e:
            raise SweepRunError(f"a worker process died ({e}); see the case folders for the runs that finished", "workers") from None
        except BaseException:  # Ctrl-C, or a row that cannot be handled: do not start the rest
            for fut in futures:
                fut.cancel()
            raise


def _distributed():
    """The ``distributed`` module, or a SweepError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise SweepError("needs Dask's distributed scheduler, which is not installed: pip install 'dask[distributed]'", "scheduler") from None
    return distributed


def _connect(address: str, timeout_s: float):
    """A Dask client on the scheduler at ``address`` (SweepRunError if unreachable)."""
    distributed = _distributed()
    try:
        return distributed.Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise SweepRunError(f"{address}: cannot connect to the Dask scheduler ({e}); start it (dask scheduler) or check the address", "scheduler") from None


def _dask(jobs: list[tuple], client, on_row: Callable[[dict[str, Any]], None]) -> None:
    distributed = _distributed()
    token = uuid.uuid4().hex[:8]
    futures = [client.submit(run_case, *job, key=f"knee-sweep-{token}-{job[0]:03d}", pure=False) for job in jobs]
    for fut in distributed.as_completed(futures, loop=client.loop):
        on_row(fut.result())


def sweep(
    base: str | Path | None,
    grid: dict[str, list[Any]],
    duration_s: float | None,
    workers: int | None = None,
    out_dir: str | Path = "runs/sweep",
    *,
    scheduler: str | None = None,
    can: str | None = "none",
    progress: bool | Progress = False,
    connect_timeout_s: float = 10.0,
) -> list[dict[str, Any]]:
    """Runs every combination of ``grid`` on the base scenario (a TOML path, or None for
    the built-in default) for ``duration_s`` simulated seconds each (None: each case's own
    ``duration_s``, which the grid may then set), ``workers`` processes at
    a time (default: one per CPU), or on the Dask cluster at ``scheduler`` (``workers`` is
    then the cluster's). Returns the rows in case order and writes ``out_dir/sweep.json``,
    ``out_dir/sweep.csv`` and ``out_dir/caseNNN/``. ``progress``: True for a rich progress
    bar on stderr, or a callback ``(done, total, row)``."""
    _check_run_args(duration_s, workers, scheduler)
    if scheduler is not None:
        _distributed()  # installed? (before any work)
    cases = prepare(base, grid, can)
    out = Path(out_dir).resolve()  # absolute: a Dask worker started in another folder writes here too
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SweepError(f"{out}: cannot be created ({e.strerror or e})", "out") from None
    jobs = [(i, values, resolved, float(resolved.duration_s if duration_s is None else duration_s), str(out / f"case{i:03d}")) for i, (values, resolved) in enumerate(cases)]
    rows: dict[int, dict[str, Any]] = {}
    t0 = time.perf_counter()
    client = _connect(scheduler, connect_timeout_s) if scheduler is not None else None

    bar = None
    if progress is True:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as Bar

        bar = Bar(TextColumn("[bold]sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[last]}", markup=False), TimeElapsedColumn(), console=Console(stderr=True, emoji=False))
        task = bar.add_task("sweep", total=len(jobs), last="")
        bar.start()

    def on_row(row: dict[str, Any]) -> None:
        rows[row["case"]] = row
        if bar is not None:
            last = f"case {row['case']}: " + (f"error {row['error']}" if row["error"] else f"{row['max_penetration_mm']} mm past the boundary")
            bar.update(task, completed=len(rows), last=last)
        elif callable(progress):
            progress(len(rows), len(jobs), row)

    try:
        if client is None:
            _local(jobs, workers, on_row)
        else:
            _dask(jobs, client, on_row)
    finally:
        if bar is not None:
            bar.stop()
        if client is not None:
            client.close()
    result = [rows[i] for i in sorted(rows)]
    meta: dict[str, Any] = {
        "base_scenario": "built-in default scenario" if base is None else str(base),
        "duration_s": None if duration_s is None else float(duration_s),
        "grid": check_grid(grid),
        "can": can,
        "executor": scheduler or f"local processes ({workers or os.cpu_count() or 1})",
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    if "seed" in grid:
        meta["over_seeds"] = over_seeds(result, [k for k in grid if k != "seed"])
    write_results(out, result, meta)
    return result


def over_seeds(rows: list[dict[str, Any]], keys: list[str]) -> list[dict[str, Any]]:
    """The cases that differ only in their seed, taken together: the largest and the median
    peak penetration, the largest per-seed 99th percentile along the boundary, the mean speed
    and hand force along it, and the safe-state entries other than the final stop."""
    import numpy as np

    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if not r["error"]:
            groups.setdefault(json.dumps([r[k] for k in keys], default=str), []).append(r)

    def values(members: list[dict[str, Any]], field: str) -> list[float]:
        return [m[field] for m in members if m.get(field) is not None]

    out = []
    for members in groups.values():
        peaks = values(members, "max_penetration_mm")
        speeds, forces = values(members, "boundary_speed_mm_s"), values(members, "boundary_hand_force_n")
        out.append(
            {
                **{k: members[0][k] for k in keys},
                "seeds": len(members),
                "peak_penetration_mm": max(peaks),
                "median_peak_penetration_mm": round(float(np.median(peaks)), 4),
                "p99_boundary_penetration_mm": max(values(members, "p99_boundary_penetration_mm"), default=None),
                "boundary_speed_mm_s": round(float(np.mean(speeds)), 3) if speeds else None,
                "boundary_hand_force_n": round(float(np.mean(forces)), 3) if forces else None,
                "unplanned_safe_states": sum(sum(c != "stop" for c in m["safe_state_causes"]) for m in members),
            }
        )
    return out


def over_seeds_table(groups: list[dict[str, Any]], keys: list[str]):
    """A rich Table of `over_seeds`."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title="over the seeds")
    for k in keys:
        t.add_column(k, justify="right")
    for title in ("seeds", "peak penetration (mm)", "median peak (mm)", "p99 along the boundary (mm)", "speed along it (mm/s)", "hand force along it (N)", "unplanned safe states"):
        t.add_column(title, justify="right")

    def num(v: Any, fmt: str) -> str:
        return "–" if v is None else format(v, fmt)

    for g in groups:
        t.add_row(
            *(escape(json.dumps(g[k], separators=(",", ":"))) for k in keys),
            str(g["seeds"]),
            num(g["peak_penetration_mm"], ".3f"),
            num(g["median_peak_penetration_mm"], ".3f"),
            num(g["p99_boundary_penetration_mm"], ".3f"),
            num(g["boundary_speed_mm_s"], ".1f"),
            num(g["boundary_hand_force_n"], ".1f"),
            str(g["unplanned_safe_states"]),
        )
    return t


def write_results(out: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> tuple[Path, Path]:
    """``sweep.json`` (the metadata and the rows) and ``sweep.csv`` (one line a row; list
    values as JSON, the causes joined by ``;``)."""
    j, c = out / "sweep.json", out / "sweep.csv"
    j.write_text(json.dumps({**meta, "rows": rows}, indent=1, default=str) + "\n")
    keys = list(meta["grid"])
    registered = [f"registration_{k}" for k in REGISTRATION_FIELDS] if any("registration_passed" in row for row in rows) else []
    columns = ["case", *keys, *SUMMARY_FIELDS, *registered, "run_dir", "recording", "error", "warnings"]
    with c.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            cells = []
            for col in columns:
                v = row.get(col)
                if col == "safe_state_causes" and v is not None:
                    v = ";".join(v)
                elif col == "warnings":
                    v = " | ".join(v or [])
                elif isinstance(v, (list, dict)):
                    v = json.dumps(v, default=str)
                cells.append("" if v is None else v)
            w.writerow(cells)
    return j, c


def results_table(rows: list[dict[str, Any]], keys: list[str]):
    """A rich Table of the rows."""
    from rich.markup import escape
    from rich.table import Table

    def _cell(v: Any) -> str:
        return escape(json.dumps(v, separators=(",", ":")))

    t = Table(title="knee-ctl sweep")
    t.add_column("case", justify="right")
    for k in keys:
        t.add_column(k, justify="right")
    t.add_column("max penetration (mm)", justify="right")
    t.add_column("p99 along the boundary (mm)", justify="right")
    t.add_column("speed along it (mm/s)", justify="right")
    t.add_column("hand force along it (N)", justify="right")
    t.add_column("free-zone speed (mm/s)", justify="right")
    t.add_column("safe-state causes")
    t.add_column("× real time", justify="right")
    for r in rows:
        if r["error"]:
            t.add_row(str(r["case"]), *(_cell(r[k]) for k in keys), "[red]error[/]", "", "", "", "", escape(r["error"]), "")
        else:
            t.add_row(
                str(r["case"]),
                *(_cell(r[k]) for k in keys),
                f"{r['max_penetration_mm']:.3f}",
                *("–" if r.get(k) is None else f"{r[k]:{fmt}}" for k, fmt in (("p99_boundary_penetration_mm", ".3f"), ("boundary_speed_mm_s", ".1f"), ("boundary_hand_force_n", ".1f"))),
                f"{r['mean_free_zone_speed_mm_s']:.1f}",
                ", ".join(r["safe_state_causes"]) or "none",
                f"{r['real_time_factor']:.1f}",
            )
    return t
