"""Foxglove scene messages with large triangle meshes, encoded in bulk: the workpiece's surface
holds some 10⁵ vertices, and a ``Point3`` object a vertex costs about a microsecond to make and
as much again to encode. Here the vertices, colours and indices of a ``TriangleListPrimitive``
are written as protobuf by numpy, and the rest of the message (ids, times) by the SDK, in
field-number order as the SDK writes it: the bytes are the SDK's own encoding of the same
message (``tests/test_scene_bytes.py``), logged on a channel of its ``foxglove.SceneUpdate``
schema."""

from __future__ import annotations

import numpy as np
from foxglove.messages import Color, SceneEntity, SceneEntityDeletion

# Protobuf's wire types: 1 a 64-bit value, 2 a length-delimited one.
_FIXED64, _LEN = 1, 2
# TriangleListPrimitive's fields: points 2, color 3, colors 4, indices 5 (packed fixed32).
_POINTS, _COLOR, _COLORS, _INDICES = 2, 3, 4, 5
# SceneEntity's triangles field; SceneUpdate's deletions and entities.
_TRIANGLES = 12
_DELETIONS, _ENTITIES = 1, 2


def _tag(field: int, wire: int) -> bytes:
    return bytes([field << 3 | wire])


def _varint(n: int) -> bytes:
    out = bytearray()
    while n >= 0x80:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _head(field: int, payload: bytes) -> bytes:
    """A length-delimited field's tag and length: the payload follows (joined once, not copied per level)."""
    return _tag(field, _LEN) + _varint(len(payload))


def _field(field: int, payload: bytes) -> bytes:
    return _head(field, payload) + payload


def _doubles(field: int, rows: np.ndarray) -> bytes:
    """Each row of `rows` (n, k) as a message of k double fields 1..k, repeated in `field`;
    a field whose value is 0 left out, as proto3 does."""
    rows = np.ascontiguousarray(rows, dtype="<f8")
    n, k = rows.shape
    if n == 0:
        return b""
    present = rows != 0.0
    out = np.empty((n, 2 + 9 * k), dtype=np.uint8)
    out[:, 0] = field << 3 | _LEN
    out[:, 1] = 9 * present.sum(axis=1)  # under 128: one byte of length
    body = out[:, 2:].reshape(n, k, 9)
    body[:, :, 0] = (np.arange(1, k + 1) << 3) | _FIXED64
    body[:, :, 1:] = rows.view(np.uint8).reshape(n, k, 8)
    if present.all():  # the common case (a vertex on no coordinate plane): every byte kept
        return out.tobytes()
    keep = np.ones((n, 2 + 9 * k), dtype=bool)
    keep[:, 2:] = np.repeat(present, 9, axis=1)
    return out[keep].tobytes()


def triangle_list(vertices_m: np.ndarray, triangles: np.ndarray, colour: Color | None = None, rgba: np.ndarray | None = None) -> bytes:
    """A ``TriangleListPrimitive``: `vertices_m` (n, 3), `triangles` (m, 3) indices into them,
    one `colour` or a colour per vertex (`rgba` (n, 4), 0-1)."""
    parts = [_doubles(_POINTS, np.asarray(vertices_m, dtype=float).reshape(-1, 3))]
    if colour is not None:
        parts.append(_field(_COLOR, colour.encode()))
    if rgba is not None:
        parts.append(_doubles(_COLORS, np.asarray(rgba, dtype=float).reshape(-1, 4)))
    idx = np.asarray(triangles).reshape(-1).astype("<u4").tobytes()
    if idx:
        parts += [_head(_INDICES, idx), idx]
    return b"".join(parts)


def entity(shell: SceneEntity, triangle_lists: list[bytes]) -> bytes:
    """`shell` (a ``SceneEntity`` without triangles) with `triangle_lists` as its triangles:
    the field after every other the shell may hold but ``texts`` and ``models``."""
    return b"".join([shell.encode(), *(x for t in triangle_lists for x in (_head(_TRIANGLES, t), t))])


def scene_update(entities: list[bytes], deletions: list[SceneEntityDeletion]) -> bytes:
    """A ``SceneUpdate`` of encoded entities (``entity``) and deletions."""
    return b"".join([*(_field(_DELETIONS, d.encode()) for d in deletions), *(x for e in entities for x in (_head(_ENTITIES, e), e))])
