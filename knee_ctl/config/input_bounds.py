"""Every input's bounds, in one place, and the checks that apply them before parsing.

A file or a request body is refused in one line naming it and the bound when it is larger
than its bound (its size is read from the file system before a byte of it is), nested deeper
(counted on the raw text, so the parser never recurses into it) or holds a longer array (on
the parsed value, before the schema). docs/safety.md lists the bounds.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Final

KIB: Final = 1024
MIB: Final = 1024 * KIB

#: A scenario file: a page of settings and a few point lists.
SCENARIO_MAX_BYTES: Final = 1 * MIB
#: A rig file (firmware_sim/rigs): a page of parameters.
RIG_MAX_BYTES: Final = 256 * KIB
#: Nesting of a scenario or rig file (tables and arrays): the deepest field (a list of
#: points in a table of a table) has four.
TOML_MAX_DEPTH: Final = 8
#: Items in one array of a scenario or rig file (the longest legitimate ones are point lists).
TOML_MAX_ARRAY: Final = 10_000
#: Points of one constraint curve or path (points_mm): a contour traced from CT has thousands;
#: its build grows as n log n (10⁵ points build in under a second, `knee-ctl bench build`),
#: and a file's array holds at most TOML_MAX_ARRAY of them. The live view's drawing allows 200.
CONSTRAINT_MAX_POINTS: Final = 100_000
#: Slices of a `slices` constraint.
CONSTRAINT_MAX_SLICES: Final = 64
#: A calibration table (knee_ctl/data/calibration, --x-table, --z-table): CSV.
CALIBRATION_MAX_BYTES: Final = 1 * MIB
CALIBRATION_MAX_ROWS: Final = 10_000
CALIBRATION_MAX_COLUMNS: Final = 64
#: A run folder's JSON files (summary.json, scenario.json, live_constraints.json).
RUN_JSON_MAX_BYTES: Final = 16 * MIB
RUN_JSON_MAX_DEPTH: Final = 32
#: A run folder's tables (telemetry.npz, host_cycles.npz): the array the header declares,
#: checked before it is read (a day of ticks at Ts2 = 625 µs and 40 columns is ~44 GB, so a
#: table is a run of at most about an hour at that rate).
RUN_TABLE_MAX_BYTES: Final = 2048 * MIB
RUN_TABLE_MAX_COLUMNS: Final = 256
#: The live view: a request body, its nesting, concurrent connections and an idle one's
#: timeout (a connection that sends nothing for this long is closed).
LIVE_BODY_MAX_BYTES: Final = 64 * KIB
LIVE_JSON_MAX_DEPTH: Final = 8
LIVE_MAX_CONNECTIONS: Final = 32
LIVE_IDLE_TIMEOUT_S: Final = 10.0
#: An error message quoting an input is cut to this many characters (one readable line).
MESSAGE_MAX_CHARS: Final = 240


class InputError(ValueError):
    """An input exceeds one of the bounds above; the message names it and the bound."""


def _size(n: int) -> str:
    if n >= MIB:
        return f"{n // MIB} MiB" if n % MIB == 0 else f"{n / MIB:.1f} MiB"
    return f"{n // KIB} KiB" if n >= KIB and n % KIB == 0 else f"{n} bytes"


def one_line(message: str, limit: int = MESSAGE_MAX_CHARS) -> str:
    """`message` on one line, cut to `limit` characters (a parser may quote a whole line)."""
    text = " ".join(str(message).split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def read_bytes(path: Path, limit: int, what: str) -> bytes:
    """The file's bytes if it is a regular file of at most `limit` bytes (checked before
    reading, and again while reading: a file that grows is cut off at the bound)."""
    try:
        st = path.stat()
    except OSError as e:
        raise InputError(f"{what} {path}: cannot be read ({e.strerror or e}); check the path") from None
    if not path.is_file():
        raise InputError(f"{what} {path}: not a regular file; give a file")
    if st.st_size > limit:
        raise InputError(f"{what} {path}: {_size(st.st_size)}, larger than the {_size(limit)} a {what} may be; check it is the right file")
    try:
        with path.open("rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise InputError(f"{what} {path}: cannot be read ({e.strerror or e}); check the path") from None
    if len(data) > limit:
        raise InputError(f"{what} {path}: larger than the {_size(limit)} a {what} may be; check it is the right file")
    return data


def read_text(path: Path, limit: int, what: str) -> str:
    """`read_bytes` decoded as UTF-8."""
    data = read_bytes(path, limit, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{what} {path}: not UTF-8 text (byte {e.start}); give a text file") from None


# The characters that open or close a level, start a string or a comment, or escape.
_TOML_TOKENS = re.compile(r'"""|\'\'\'|["\'#\[\]{}\n]')
_JSON_TOKENS = re.compile(r'\\.|["\[\]{}]', re.S)


def _escaped(text: str, i: int) -> bool:
    """Whether the character at `i` follows an odd run of backslashes."""
    n = 0
    while i > n and text[i - n - 1] == "\\":
        n += 1
    return n % 2 == 1


def toml_depth(text: str, limit: int, origin: str) -> None:
    """Refuses TOML nested deeper than `limit` arrays and inline tables, counted on the text
    (strings and comments skipped), so that the parser never recurses that deep."""
    depth = 0
    in_str: str | None = None  # the delimiter of the string we are in
    comment = False
    line = 1
    for m in _TOML_TOKENS.finditer(text):
        t = m.group()
        if t == "\n":
            line += 1
            comment = False
            if in_str in ('"', "'"):
                in_str = None  # a one-line string does not span lines; the parser says so
            continue
        if comment:
            continue
        if in_str is not None:
            if in_str in ('"', '"""') and t[0] == '"':
                if _escaped(text, m.start()) or (in_str == '"""' and t == '"'):
                    continue
                in_str = None
            elif t == in_str:
                in_str = None
            continue
        if t in ('"""', "'''", '"', "'"):
            in_str = t
        elif t == "#":
            comment = True
        elif t in "[{":
            depth += 1
            if depth > limit:
                raise InputError(f"{origin}: line {line}: nested deeper than {limit} levels of arrays or tables; no field is, check the brackets")
        elif t in "]}":
            depth = max(0, depth - 1)


def json_depth(data: bytes | str, limit: int, origin: str) -> None:
    """Refuses JSON nested deeper than `limit` arrays and objects, counted on the text."""
    text = data.decode("utf-8", "replace") if isinstance(data, bytes) else data
    depth = 0
    in_str = False
    for m in _JSON_TOKENS.finditer(text):
        t = m.group()
        if t.startswith("\\"):
            continue
        if t == '"':
            in_str = not in_str
        elif in_str:
            continue
        elif t in "[{":
            depth += 1
            if depth > limit:
                raise InputError(f"{origin}: nested deeper than {limit} levels of arrays or objects")
        else:
            depth = max(0, depth - 1)


def check_tree(value: Any, origin: str, max_depth: int, max_array: int) -> None:
    """Refuses a parsed value nested deeper than `max_depth` (dotted keys nest without
    brackets) or with an array longer than `max_array`, naming the field."""
    stack: list[tuple[Any, str, int]] = [(value, "", 0)]
    while stack:
        v, where, d = stack.pop()
        if isinstance(v, dict | list) and d >= max_depth:
            raise InputError(f"{origin}: {where or 'the file'}: nested deeper than {max_depth} levels; no field is, check the arrays and tables")
        if isinstance(v, dict):
            stack.extend((x, f"{where}.{k}" if where else str(k), d + 1) for k, x in v.items())
        elif isinstance(v, list):
            if len(v) > max_array:
                raise InputError(f"{origin}: {where or 'an array'}: {len(v)} items, more than the {max_array} an array may hold")
            stack.extend((x, f"{where}[{i}]", d + 1) for i, x in enumerate(v))
