"""Corrupt inputs: each gives a one-line error naming the problem and exit code 2, no traceback."""

from __future__ import annotations

import contextlib
import io
import json
import re
import resource
import shutil
import subprocess
import sys
import tomllib
import traceback
from collections import Counter
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from knee_ctl import _native
from knee_ctl.cli.main import main
from knee_ctl.config import input_bounds as lim
from knee_ctl.config import scenario
from knee_ctl.config.scenario import ScenarioError, default_scenario_text

DEFAULT = default_scenario_text()


def _cli(tmp_path, content: bytes) -> subprocess.CompletedProcess:
    p = tmp_path / "s.toml"
    p.write_bytes(content)
    return subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "sim", "--scenario", str(p), "--out", str(tmp_path / "o"), "--duration", "0.1"], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    "content",
    [
        DEFAULT[: DEFAULT.index("kd_boundary") + len("kd_bounda")].encode(),  # truncated mid-key
        b"\x00\xff\xfe random bytes \x13\x37",
        DEFAULT.replace("radius_mm = 20.0", 'radius_mm = "twenty"').encode(),  # wrong type
        DEFAULT.replace("[strategy]", "[strategy\n").encode(),  # malformed
        DEFAULT.replace("kp_free = [0.0, 0.0, 0.0]", "kp_free = 7").encode(),
        DEFAULT.replace('type = "circle"', 'type = "points"').replace("radius_mm = 20.0", "points_mm = [[0, 0], [1, 1], [2, 0]]").encode(),
        DEFAULT.replace("deadman = [[0.0, true]]", "deadman = [[2.0, true], [1.0, false]]").encode(),
        DEFAULT.replace('can = "virtual"', 'can = "warp:drive"').encode(),
    ],
    ids=["truncated", "random-bytes", "wrong-type", "malformed", "scalar-for-list", "three-points", "script-order", "bad-can"],
)
def test_corrupt_scenarios_fail_in_one_line(tmp_path, content):
    proc = _cli(tmp_path, content)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) <= 2 and lines[0].startswith("scenario error"), proc.stderr


_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12,
)
_base = tomllib.loads(DEFAULT)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(_base)), st.data())
def test_random_scenarios_never_crash_the_loader(section, data):
    """Any value anywhere: the loader either accepts the scenario or raises ScenarioError."""
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in _base.items()}
    if isinstance(doc[section], dict) and doc[section] and data.draw(st.booleans()):
        key = data.draw(st.sampled_from(sorted(doc[section])))
        doc[section][key] = data.draw(_values)
    else:
        doc[section] = data.draw(_values)
    with contextlib.suppress(ScenarioError):
        scenario.resolve(doc, Path.cwd())


# ---------------------------------------------------------------------------------------
# Every kind of input, every kind of damage, through the real command line: each is either
# accepted or refused with exit 2 and one line on stderr; never a traceback, never gigabytes.


RIG = str(_native.default_rig_toml())
TABLE = resources.files("knee_ctl").joinpath("data/calibration/thesis_table_b1_xy.csv").read_text()
KINDS = ("scenario", "rig", "calibration", "summary.json", "scenario.json", "telemetry.npz", "recorded log")
DAMAGE = ("truncated", "oversized", "deep", "wrong-type", "binary", "huge-array", "nan-inf", "unicode")


def _main(argv: list[str]) -> tuple[int | str, str]:
    """The real entry point in-process: (exit code, or the exception's name; stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code: int | str = main(argv)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        except BaseException as e:  # noqa: BLE001 (the very thing counted)
            code = type(e).__name__
            err.write("".join(traceback.format_exc().splitlines(True)[-6:]))
    return code, err.getvalue()


def _numbers(text: str) -> list[re.Match]:
    return list(re.finditer(r"(?<=[=\[, ])-?\d+\.\d+(?=[\],\s])", text))


def _damage(text: str, how: str, data, limit: int, json_like: bool) -> bytes:
    """`text` (TOML, CSV or JSON) damaged in one way."""
    draw = data.draw
    if how == "truncated":
        return text[: draw(st.integers(0, len(text) - 1))].encode()
    if how == "oversized":
        return text.encode() + (b" " if json_like else b"\n#") + b"x" * (limit + draw(st.integers(1, 1000)))
    if how == "binary":
        return draw(st.sampled_from([b"", text[:100].encode()])) + draw(st.binary(min_size=1, max_size=400))
    nums = _numbers(text)
    m = draw(st.sampled_from(nums)) if nums else None
    at = (m.start(), m.end()) if m else (len(text), len(text))
    if how == "deep":
        n = draw(st.integers(lim.TOML_MAX_DEPTH + 1, 200_000))
        new = "[" * n + "]" * n
    elif how == "wrong-type":
        new = draw(st.sampled_from(['"text"', "true", "{}" if json_like else "{ a = 1 }", "[]", '[1, "a"]', "1979-05-27T07:32:00Z" if not json_like else "null"]))
    elif how == "huge-array":
        new = "[" + ",".join(["1.0"] * draw(st.integers(lim.TOML_MAX_ARRAY + 1, 3 * lim.TOML_MAX_ARRAY))) + "]"
    elif how == "nan-inf":
        new = draw(st.sampled_from(["nan", "inf", "-inf", "NaN", "Infinity", "1e309"]))
    else:  # unicode: in a value, or anywhere
        new = json.dumps(draw(st.text(min_size=1, max_size=20)), ensure_ascii=False)
        if draw(st.booleans()):
            i = draw(st.integers(0, len(text)))
            at, new = (i, i), draw(st.text(min_size=1, max_size=20))
    return (text[: at[0]] + new + text[at[1] :]).encode("utf-8", "surrogatepass")


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("base") / "run"
    assert main(["sim", "--duration", "0.05", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_malformed_inputs_of_every_kind_are_refused_cleanly(tmp_path_factory, base_run, capsys):
    counts: Counter = Counter()
    others: list[str] = []
    peak0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    @settings(max_examples=120, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.sampled_from(KINDS), st.sampled_from(DAMAGE), st.data())
    def case(kind, how, data):
        d = tmp_path_factory.mktemp("case")
        if kind == "scenario":
            f = d / "s.toml"
            f.write_bytes(_damage(DEFAULT, how, data, lim.SCENARIO_MAX_BYTES, False))
            argv, accepted = ["sim", "--scenario", str(f), "--out", str(d / "o"), "--duration", "0.01"], _loads(f)
        elif kind == "rig":
            (d / "rig.toml").write_bytes(_damage(RIG, how, data, lim.RIG_MAX_BYTES, False))
            f = d / "s.toml"
            f.write_text(DEFAULT.replace('file = "thesis"', 'file = "rig.toml"', 1))
            argv, accepted = ["sim", "--scenario", str(f), "--out", str(d / "o"), "--duration", "0.01"], _loads(f)
        elif kind == "calibration":
            f = d / "t.csv"
            f.write_bytes(_damage(TABLE, how, data, lim.CALIBRATION_MAX_BYTES, False).replace(b"\x00", b"\x01"))
            argv, accepted = ["calibrate", "--x-table", str(f)], None
        else:
            run = d / "run"
            shutil.copytree(base_run, run)
            f = run / ("telemetry.npz" if kind == "recorded log" else kind)
            if f.suffix == ".npz":
                raw = f.read_bytes()
                cut = data.draw(st.integers(0, len(raw) - 1))
                f.write_bytes(raw[:cut] if how == "truncated" else raw[:cut] + data.draw(st.binary(min_size=1, max_size=200)) + raw[cut + 1 :])
            else:
                f.write_bytes(_damage(f.read_text(), how, data, lim.RUN_JSON_MAX_BYTES, True))
            command = ["identify", "--log"] if kind == "recorded log" else [data.draw(st.sampled_from(["export", "plot", "report"]))]
            argv, accepted = [*command, str(run)], None
        if accepted is True:  # a valid file: no need to run it
            counts["tried"] += 1
            counts["accepted"] += 1
            return
        code, err = _main(argv)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        counts["tried"] += 1
        if code == 0 and accepted is None:
            counts["accepted"] += 1
        # One line, or one line per problem of a scenario file (all are reported at once).
        elif code == 2 and (len(lines) == 1 or all(ln.startswith("scenario error: ") for ln in lines)) and "Traceback" not in err:
            counts["refused cleanly"] += 1
        else:
            counts["anything else"] += 1
            others.append(f"{kind}/{how}: exit {code}: {err[-600:]}")

    case()
    peak_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak0) / 1024
    with capsys.disabled():
        print(f"\nmalformed inputs: {dict(counts)}; peak memory grew {peak_mb:.0f} MB")
    assert not others, others
    assert counts["refused cleanly"] > counts["tried"] // 2
    assert peak_mb < 1024, "no input may cost a gigabyte"


def _loads(path: Path) -> bool | None:
    """True if the scenario loads (the CLI would run it), None if not (the CLI must refuse it)."""
    try:
        scenario.load(path)
    except ScenarioError:
        return None
    return True


@pytest.mark.parametrize(
    ("argv_of", "first"),
    [
        (lambda d, base: ["sim", "--scenario", str(_write(d / "s.toml", DEFAULT + "\nx = " + "[" * 100_000 + "]" * 100_000)), "--out", str(d / "o")], "scenario error"),
        (lambda d, base: ["sim", "--scenario", str(_write(d / "s.toml", DEFAULT + "#" * (2 * lim.SCENARIO_MAX_BYTES))), "--out", str(d / "o")], "scenario error"),
        (lambda d, base: ["calibrate", "--z-table", str(_write(d / "t.csv", "fz_gw,vz_code\n" + "1,2\n" * (lim.CALIBRATION_MAX_ROWS + 1)))], "knee-ctl calibrate"),
        (lambda d, base: ["export", str(_run_with(d, base, "summary.json", "[" * 50_000))], "knee-ctl export"),
        (lambda d, base: ["sim", "--out", str(_write(d / "f", "a file"))], "knee-ctl sim"),
    ],
    ids=["deep-scenario", "oversized-scenario", "long-table", "deep-summary", "out-is-a-file"],
)
def test_a_few_as_real_processes(tmp_path, base_run, argv_of, first):
    proc = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", *argv_of(tmp_path, base_run)], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith(first), proc.stderr


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _run_with(d: Path, base: Path, name: str, text: str) -> Path:
    run = d / "run"
    shutil.copytree(base, run)
    (run / name).write_text(text)
    return run
