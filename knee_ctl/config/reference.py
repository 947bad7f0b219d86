"""The scenario reference (docs/scenario.md) and the JSON Schema for TOML editors, both read
from the schema's declarations (:mod:`knee_ctl.config.schema`), so neither can drift from the
checks."""

from __future__ import annotations

import json
from typing import Any

import msgspec
import msgspec.inspect as mi

from knee_ctl.config.schema import DEFAULT_TAGS, Scenario

#: The markers between which docs/scenario.md holds the generated reference.
BEGIN = "<!-- scenario-reference:begin -->"
END = "<!-- scenario-reference:end -->"


def _unwrap(t: mi.Type) -> tuple[mi.Type, dict[str, Any], str]:
    """The type under its metadata, the metadata's `extra`, and its description."""
    extra: dict[str, Any] = {}
    description = ""
    while isinstance(t, mi.Metadata):
        extra = {**(t.extra or {}), **extra}
        description = description or str((t.extra_json_schema or {}).get("description", ""))
        t = t.type
    return t, extra, description


def _optional(t: mi.Type) -> mi.Type:
    """`X | None` as X: TOML has no null, an absent key is the None."""
    if isinstance(t, mi.UnionType):
        rest = [m for m in t.types if not isinstance(m, mi.NoneType)]
        if len(rest) == 1:
            return rest[0]
    return t


def _bounds(t: mi.Type) -> str:
    if isinstance(t, (mi.FloatType, mi.IntType)):
        parts = []

        def num(v: float) -> str:
            return str(v) if isinstance(t, mi.IntType) else f"{v:g}"

        if t.gt is not None:
            parts.append(f"> {num(t.gt)}")
        if t.ge is not None:
            parts.append(f"≥ {num(t.ge)}")
        if t.le is not None:
            parts.append(f"≤ {num(t.le)}")
        return ", ".join(parts)
    if isinstance(t, mi.TupleType):
        inner = {_bounds(_unwrap(i)[0]) for i in t.item_types}
        return f"each {inner.pop()}" if len(inner) == 1 and "" not in inner else ""
    if isinstance(t, (mi.ListType, mi.VarTupleType)) and t.min_length is not None:
        return f"≥ {t.min_length}" + ("" if t.max_length is None else f", ≤ {t.max_length}") + " entries"
    return ""


def _type_text(t: mi.Type) -> str:
    t = _unwrap(_optional(t))[0]
    if isinstance(t, mi.FloatType):
        return "number"
    if isinstance(t, mi.IntType):
        return "integer"
    if isinstance(t, mi.BoolType):
        return "bool"
    if isinstance(t, mi.StrType):
        return "string"
    if isinstance(t, mi.LiteralType):
        return " or ".join(f'`"{v}"`' for v in t.values)
    if isinstance(t, mi.TupleType):
        items = [_type_text(i) for i in t.item_types]
        return f"[{len(items)} numbers]" if set(items) == {"number"} else "[" + ", ".join(items) + "]"
    if isinstance(t, (mi.ListType, mi.VarTupleType)):
        inner = _unwrap(t.item_type)[0]
        if isinstance(inner, (mi.StructType, mi.UnionType)):
            return "tables"
        if isinstance(inner, (mi.ListType, mi.VarTupleType)):
            return "list of [x, y] points" if not isinstance(_unwrap(inner.item_type)[0], mi.TupleType) else "list of lists"
        return f"list of {_type_text(inner)}"
    if isinstance(t, mi.StructType) or (isinstance(t, mi.UnionType) and all(isinstance(_unwrap(m)[0], mi.StructType) for m in t.types)):
        return "table"
    if isinstance(t, mi.UnionType):  # an optional field's None is its default ("none"), not a type to write
        return " or ".join(_type_text(m) for m in t.types if not isinstance(m, mi.NoneType))
    return type(t).__name__


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return str(v)


def _default_text(f: mi.Field, extra: dict[str, Any]) -> str:
    if "default_text" in extra:
        return str(extra["default_text"])
    if f.required:
        return "required"
    if f.default is msgspec.NODEFAULT:
        return "—"
    if f.default is None:
        return "none"
    return f"`{_toml(f.default)}`"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _rows(table: str, members: list[mi.StructType], default_tag: str | None = None) -> list[str]:
    """One row per field of a table; for a table of several kinds (constraint types, strategy
    names, hand models), the kinds that have the field. `default_tag`: the kind a table whose
    tag is left out is."""
    tag_field = members[0].tag_field
    order: list[str] = []
    where: dict[str, list[str]] = {}
    info: dict[str, mi.Field] = {}
    meanings: dict[str, dict[str, list[str]]] = {}  # field → description → the kinds it is theirs
    for m in members:
        for f in m.fields:
            if f.encode_name not in info:
                order.append(f.encode_name)
                info[f.encode_name] = f
            where.setdefault(f.encode_name, []).append(str(m.tag))
            d = _unwrap(_optional(f.type))[2] or _unwrap(f.type)[2]
            meanings.setdefault(f.encode_name, {}).setdefault(d, []).append(str(m.tag))
    rows = []
    if tag_field:
        tags = ", ".join(f'`"{m.tag}"`' for m in members)
        default = "required" if default_tag is None else f'`"{default_tag}"`'
        rows.append(f"| {table} | `{tag_field}` | {tags} | — | — | {default} | which kind of {table}: the rows below say which kinds take each field |")
    for name in order:
        f = info[name]
        t, extra, _ = _unwrap(_optional(f.type))
        if len(where[name]) == len(members) and len(meanings[name]) == 1:
            meaning = next(iter(meanings[name]))
        else:
            meaning = "; ".join(f"{', '.join(kinds)}: {d}" for d, kinds in meanings[name].items())
        unit = str(extra.get("unit", ""))
        unit = "" if unit in ("bool", "integer") else unit  # the type column says it
        rows.append(f"| {table} | `{name}` | {_cell(_type_text(f.type))} | {_cell(unit)} | {_cell(_bounds(t))} | {_cell(_default_text(f, extra))} | {_cell(meaning)} |")
    return rows


def _members(t: mi.Type) -> list[mi.StructType]:
    t = _unwrap(t)[0]
    if isinstance(t, mi.StructType):
        return [t]
    if isinstance(t, mi.UnionType):  # an optional table's kinds are a union inside `| None`
        return [m for x in t.types for m in _members(x)]
    return []


def markdown() -> str:
    """The scenario reference: every table and field with its type, unit, bounds, default and
    meaning, from the schema."""
    top = mi.type_info(Scenario)
    assert isinstance(top, mi.StructType)
    lines = [
        "| table | field | type | unit | bounds | default | meaning |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    scalars = [f for f in top.fields if not _members(f.type)]
    lines += _rows("top", [mi.StructType(cls=Scenario, fields=tuple(scalars), tag_field=None, tag=None, array_like=False, forbid_unknown_fields=True)])
    for f in top.fields:
        members = _members(f.type)
        if not members:
            continue
        lines += _rows(f"`[{f.encode_name}]`", members, DEFAULT_TAGS.get(f.encode_name, (None, None))[1])
        for m in members:  # tables inside a table: [cutting.workpiece]; arrays of them: [[constraint.slices]]
            for g in m.fields:
                inner = _unwrap(g.type)[0]
                if isinstance(inner, (mi.ListType, mi.VarTupleType)) and _members(inner.item_type):
                    name = f"`[[{f.encode_name}.{g.encode_name}]]`"
                    kinds = _members(inner.item_type)
                elif _members(g.type):
                    name = f"`[{f.encode_name}.{g.encode_name}]`"
                    kinds = _members(g.type)
                else:
                    continue
                if not any(line.startswith(f"| {name} ") for line in lines):
                    lines += _rows(name, kinds)
    return "\n".join(lines) + "\n"


def _units_by_class() -> dict[str, dict[str, str]]:
    """For the JSON Schema's descriptions: each class's fields' units, by class name."""
    out: dict[str, dict[str, str]] = {}

    def visit(t: mi.Type) -> None:
        t = _unwrap(t)[0]
        if isinstance(t, mi.StructType):
            name = t.cls.__name__
            if name in out:
                return
            out[name] = {f.encode_name: str(_unwrap(_optional(f.type))[1].get("unit", "") or _unwrap(f.type)[1].get("unit", "")) for f in t.fields}
            for f in t.fields:
                visit(f.type)
        elif isinstance(t, mi.UnionType):
            for m in t.types:
                visit(m)
        elif isinstance(t, (mi.ListType, mi.VarTupleType)):
            visit(t.item_type)

    visit(mi.type_info(Scenario))
    return out


def _draft7(node: Any) -> Any:
    """msgspec's 2020-12 schema in the draft-07 form TOML editors read (Taplo, Even Better
    TOML): `definitions`, array `items` for tuples, no null branches (TOML has no null)."""
    if isinstance(node, list):
        return [_draft7(x) for x in node]
    if not isinstance(node, dict):
        return node
    out: dict[str, Any] = {}
    for k, v in node.items():
        if k == "$ref":
            out[k] = str(v).replace("#/$defs/", "#/definitions/")
        elif k == "$defs":
            out["definitions"] = _draft7(v)
        elif k == "prefixItems":
            out["items"] = _draft7(v)
        elif k == "items" and v is False:
            out["additionalItems"] = False
        elif k == "discriminator":
            continue  # OpenAPI's, not JSON Schema's
        elif k == "anyOf":
            kept = [_draft7(x) for x in v if x != {"type": "null"}]
            if len(kept) == 1:
                out.update(kept[0])
            else:
                out[k] = kept
        elif k == "default" and v is None:
            continue
        else:
            out[k] = _draft7(v)
    return out


def _tag_of(refs: list[str], defs: dict[str, Any]) -> tuple[str, list[str]] | None:
    """The field that tells a tagged union's members apart (each member's own single value),
    and the values, or None if `refs` are not such a union."""
    members = [defs.get(r.rsplit("/", 1)[-1], {}) for r in refs]
    common = set.intersection(*(set(m.get("properties", {})) for m in members)) if members else set()
    for field in sorted(common):
        values = [m["properties"][field].get("enum") for m in members]
        if all(isinstance(v, list) and len(v) == 1 for v in values):
            return field, [v[0] for v in values]
    return None


def _if_then(node: Any, defs: dict[str, Any]) -> Any:
    """A tagged union's `anyOf` as `if`/`then` on its tag (`type`, `name`, `model`, `kind`): an
    editor then points at the field that is wrong in the member the tag names, not at "not valid
    under any of the given schemas". The tag itself is checked against every member's value."""
    if isinstance(node, list):
        return [_if_then(x, defs) for x in node]
    if not isinstance(node, dict):
        return node
    out = {k: _if_then(v, defs) for k, v in node.items()}
    members = out.get("anyOf")
    if isinstance(members, list) and members and all(set(m) == {"$ref"} for m in members):
        found = _tag_of([m["$ref"] for m in members], defs)
        if found is not None:
            field, values = found
            del out["anyOf"]
            defaulted = {kind for tag, kind in DEFAULT_TAGS.values() if tag == field}
            out["type"] = "object"
            out["properties"] = {field: {"enum": values, "description": f"which kind of table this is: {', '.join(map(str, values))}"}}
            if not defaulted & set(values):
                out["required"] = [field]
            out["allOf"] = [
                # A kind whose tag may be left out is also the one meant when it is.
                {"if": {"properties": {field: {"const": v}}} if v in defaulted else {"properties": {field: {"const": v}}, "required": [field]}, "then": m}
                for v, m in zip(values, members, strict=True)
            ]
    return out


def json_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (draft-07)."""
    raw = msgspec.json.schema(Scenario)
    for tag, kind in DEFAULT_TAGS.values():  # the kind whose tag may be left out does not require it
        for d in raw.get("$defs", {}).values():
            if d.get("properties", {}).get(tag) == {"enum": [kind]} and tag in d.get("required", []):
                d["required"] = [f for f in d["required"] if f != tag]
    units = _units_by_class()
    for name, d in raw.get("$defs", {}).items():
        for field, prop in d.get("properties", {}).items():
            unit = units.get(name, {}).get(field, "")
            if unit and "description" in prop:
                prop["description"] = f"{prop['description']} [{unit}]"
    schema = _draft7(json.loads(json.dumps(raw)))  # tuples to lists
    schema = _if_then(schema, schema.get("definitions", {}))
    return {
        "$schema": "http://json-schema.org/draft-07/schema#",
        "$id": "https://knee-ctl.invalid/scenario.schema.json",
        "title": "knee-ctl scenario",
        "description": "A knee-ctl scenario file (TOML). Generated by `knee-ctl schema` from knee_ctl/config/schema.py; the loader's checks between fields (Ts2 below Ts1, …) are in docs/scenario.md.",
        **schema,
    }


def with_reference(page: str) -> str:
    """`page` (docs/scenario.md) with the text between its markers replaced by :func:`markdown`."""
    start, end = page.find(BEGIN), page.find(END)
    if start < 0 or end < start:
        raise ValueError(f"the page has no {BEGIN} … {END} markers to put the reference between")
    return page[: start + len(BEGIN)] + "\n" + markdown() + page[end:]
