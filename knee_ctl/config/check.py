"""Checks a parsed scenario against the schema, with messages that name the field and the fix.

The checks read the schema's own declarations (msgspec's type information: types, `Meta`
bounds, tags, defaults), so a bound is written once, in :mod:`knee_ctl.config.schema`. A
library's default message ("Expected `float` >= 0.0 - at `$.x`") says neither what was given
nor what to do; these say both, in one line.
"""

from __future__ import annotations

import difflib
import functools
import math
from typing import Any, TypeVar

import msgspec
import msgspec.inspect as mi

from knee_ctl.config.errors import ScenarioError, ScenarioErrors, problems_of
from knee_ctl.config.input_bounds import CONSTRAINT_MAX_POINTS

#: Where the fields are documented (the messages point at it).
REFERENCE = "the scenario reference (docs/scenario.md)"


def given(v: Any, limit: int = 60) -> str:
    """The given value as the message shows it, shortened when long."""
    r = repr(v)
    return r if len(r) <= limit else r[: limit - 1] + "…"


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _unwrap(t: mi.Type) -> tuple[mi.Type, dict[str, Any]]:
    extra: dict[str, Any] = {}
    while isinstance(t, mi.Metadata):
        extra = {**(t.extra or {}), **extra}
        t = t.type
    return t, extra


def _bound_error(v: float, t: mi.FloatType | mi.IntType) -> str | None:
    """What is wrong with `v` against `t`'s bounds, or None."""
    if t.gt is not None and not v > t.gt:
        return "must be positive" if t.gt == 0 else f"must be above {t.gt:g}"
    lo, hi = t.ge, t.le
    if isinstance(t, mi.IntType) and lo is not None and hi is not None and not lo <= v <= hi:
        return f"must be between {lo} and {hi}"
    if lo is not None and v < lo:
        return f"must be at least {lo:g}"
    if hi is not None and v > hi:
        return f"must be at most {hi:g}"
    return None


def _fits(v: Any, t: mi.Type) -> bool:
    """Whether `v` passes `t` (for the members of an untagged union)."""
    try:
        check(v, t, "")
    except ScenarioError:
        return False
    return True


def check(v: Any, t: mi.Type, path: str) -> None:
    """Raises ScenarioError, naming `path`, if `v` does not fit `t`."""
    t, extra = _unwrap(t)
    own = extra.get("check")
    message = extra.get("message")
    if own is not None and "points" in own:
        check_points(v, path, tuple(own["points"]), int(own["least"]))
        return
    if message is not None:
        try:
            check(v, t, path)
        except ScenarioError as e:
            if str(e).startswith((f"{path}[", f"[{path}[")):  # one of its entries, named by its own path
                raise
            raise ScenarioError(f"{path}: {message} (given {given(v)})" if isinstance(v, (list, dict)) else f"{path} = {given(v)}: {message}") from None
        return
    if isinstance(t, mi.StructType):
        check_struct(v, t, path)
    elif isinstance(t, mi.UnionType):
        _check_union(v, t, path)
    elif isinstance(t, mi.FloatType):
        if not _number(v):
            raise ScenarioError(f"{path} = {given(v)}: must be a number")
        x = float(v)
        if not math.isfinite(x):
            raise ScenarioError(f"{path} = {x}: must be finite (no nan or inf)")
        problem = _bound_error(x, t)
        if problem:
            raise ScenarioError(f"{path} = {x}: {problem}")
    elif isinstance(t, mi.IntType):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{path} = {given(v)}: must be a whole number")
        problem = _bound_error(v, t)
        if problem:
            raise ScenarioError(f"{path} = {v}: {problem}")
    elif isinstance(t, mi.BoolType):
        if not isinstance(v, bool):
            raise ScenarioError(f"{path} = {given(v)}: must be true or false")
    elif isinstance(t, mi.StrType):
        if not isinstance(v, str):
            raise ScenarioError(f"{path} = {given(v)}: must be text (a quoted string)")
    elif isinstance(t, mi.LiteralType):
        if v not in t.values or isinstance(v, bool):
            raise ScenarioError(f"{path} = {given(v)}: must be one of {', '.join(map(str, t.values))}")
    elif isinstance(t, mi.TupleType):
        _check_tuple(v, t, path)
    elif isinstance(t, (mi.VarTupleType, mi.ListType)):
        if not isinstance(v, list):
            raise ScenarioError(f"{path} = {given(v)}: must be a list")
        if t.min_length is not None and len(v) < t.min_length:
            raise ScenarioError(f"{path}: {len(v)} given; give at least {t.min_length}")
        if t.max_length is not None and len(v) > t.max_length:
            raise ScenarioError(f"{path}: {len(v)} given; give at most {t.max_length}")
        for i, item in enumerate(v):
            check(item, t.item_type, f"{path}[{i}]")
    elif isinstance(t, mi.NoneType):
        if v is not None:
            raise ScenarioError(f"{path} = {given(v)}: must be absent")
    else:  # a schema type this checker does not know: a bug in the schema, not the file
        raise TypeError(f"{path}: the scenario checker has no rule for {t!r}")


def _check_tuple(v: Any, t: mi.TupleType, path: str) -> None:
    items = [_unwrap(i)[0] for i in t.item_types]
    n = len(items)
    if all(isinstance(i, mi.FloatType) for i in items):
        if not isinstance(v, list) or len(v) != n or not all(_number(x) for x in v):
            raise ScenarioError(f"{path} = {given(v)}: must be a list of {n} numbers")
        if not all(math.isfinite(float(x)) for x in v):
            raise ScenarioError(f"{path} = {given(v)}: every entry must be finite (no nan or inf)")
        for i, (x, it) in enumerate(zip(v, items, strict=True)):
            assert isinstance(it, mi.FloatType)
            problem = _bound_error(float(x), it)
            if problem:
                if it.ge == 0 and it.le is None and it.gt is None:
                    raise ScenarioError(f"{path} = {given(v)}: entries must be zero or positive")
                raise ScenarioError(f"{path}[{i}] = {float(x)}: {problem}")
        return
    if not isinstance(v, list) or len(v) != n:
        raise ScenarioError(f"{path} = {given(v)}: must be a list of {n} entries")
    for i, (x, it) in enumerate(zip(v, t.item_types, strict=True)):
        check(x, it, f"{path}[{i}]")


def _check_union(v: Any, t: mi.UnionType, path: str) -> None:
    members = [_unwrap(m)[0] for m in t.types]
    structs = [m for m in members if isinstance(m, mi.StructType)]
    if structs and all(s.tag_field for s in structs):
        tag_field = structs[0].tag_field
        assert tag_field is not None
        if not isinstance(v, dict):
            raise ScenarioError(f"{path} = {given(v)}: must be a table; write it as [{path}] with its fields")
        if tag_field not in v:
            raise ScenarioError(f"{path}.{tag_field}: missing; add it to the scenario file")
        tags = {s.tag: s for s in structs}
        tag = v[tag_field]
        if not isinstance(tag, str) or tag not in tags:
            raise ScenarioError(f"{path}.{tag_field} = {given(tag)}: must be one of {', '.join(map(str, tags))}")
        check_struct(v, tags[tag], path)
        return
    if v is None and any(isinstance(m, mi.NoneType) for m in members):
        return
    rest = [m for m in t.types if not isinstance(_unwrap(m)[0], mi.NoneType)]
    if len(rest) == 1:
        check(v, rest[0], path)
        return
    if not any(_fits(v, m) for m in rest):
        raise ScenarioError(f"{path} = {given(v)}: does not fit any of its forms; see {REFERENCE}")


def check_struct(v: Any, t: mi.StructType, path: str) -> None:
    """A table: unknown keys first (a misspelt key is named as given), then each field in order."""
    if not isinstance(v, dict):
        if not path:
            raise ScenarioError(f"the scenario = {given(v)}: must be a table of settings")
        raise ScenarioError(f"{path} = {given(v)}: must be a table; write it as [{path}] with its fields")
    known = {f.encode_name for f in t.fields} | ({t.tag_field} if t.tag_field else set())
    problems: list[str] = []
    where = f"[{path}]" if path else "the top level"
    for k in sorted(str(k) for k in set(v) - known):
        close = difflib.get_close_matches(k, sorted(known), n=2, cutoff=0.6)
        hint = f" (did you mean {' or '.join(close)}?)" if close else ""
        problems.append(f"{where} has unknown field(s) {k}; check the spelling against {REFERENCE}{hint}")
    for f in t.fields:  # every field, so that one pass reports every problem of the file
        name = f"{path}.{f.encode_name}" if path else f.encode_name
        if f.encode_name not in v:
            if f.required:
                problems.append(f"{name}: missing; add it to the scenario file")
            continue
        try:
            check(v[f.encode_name], f.type, name)
        except ScenarioError as e:
            problems += problems_of(e)
    if len(problems) == 1:
        raise ScenarioError(problems[0])
    if problems:
        raise ScenarioErrors(problems)


def check_points(v: Any, path: str, dims: tuple[int, ...], least: int) -> None:
    """A list of [x, y] (or [x, y, z] where allowed) points in mm."""
    shape = " or ".join("[" + ", ".join("xyz"[:d]) + "]" for d in dims)
    if not isinstance(v, list) or not v or not all(isinstance(p, list) and len(p) in dims for p in v):
        raise ScenarioError(f"{path}: give a list of {shape} points in mm, relative to the constraint's centre")
    if len({len(p) for p in v}) != 1:
        raise ScenarioError(f"{path}: mixes points of {sorted({len(p) for p in v})} coordinates; give every point as {shape}")
    if not all(_number(x) for p in v for x in p):
        raise ScenarioError(f"{path}: every coordinate must be a number")
    if not all(math.isfinite(float(x)) for p in v for x in p):
        raise ScenarioError(f"{path}: every coordinate must be finite (no nan or inf)")
    if len(v) < least:
        raise ScenarioError(f"{path}: {len(v)} point(s) given; give at least {least}")
    if len(v) > CONSTRAINT_MAX_POINTS:  # each point costs the constraint's tables time and memory
        raise ScenarioError(f"{path}: {len(v)} points given; give at most {CONSTRAINT_MAX_POINTS}")


T = TypeVar("T")


@functools.cache
def _info(cls: Any) -> mi.StructType:
    info = mi.type_info(cls)
    assert isinstance(info, mi.StructType)
    return info


def convert(data: Any, cls: type[T], path: str = "") -> T:
    """`data` (the table at dotted `path`) checked against `cls` (messages above), then built as
    the typed, frozen object."""
    check_struct(data, _info(cls), path)  # type: ignore[arg-type]  # a Struct class is hashable
    try:
        return msgspec.convert(data, cls)
    except msgspec.ValidationError as e:  # the checks above let nothing through that msgspec refuses
        raise ScenarioError(f"scenario: {e}; see {REFERENCE}") from None
