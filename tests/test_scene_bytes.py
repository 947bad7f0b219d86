"""The scene's bulk encoding of triangle meshes is the SDK's own encoding of the same message,
byte for byte, and reads back through the recording's protobuf decoder."""

from __future__ import annotations

import numpy as np
from foxglove.messages import Color, Duration, Point3, SceneEntity, SceneEntityDeletion, SceneEntityDeletionType, SceneUpdate, Timestamp, TriangleListPrimitive
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from knee_ctl.recording import scene_bytes

# Values that proto3 leaves out (0, −0) or writes (others, of any magnitude).
VALUE = st.sampled_from([0.0, -0.0, 1.0, -2.5e-3, 0.157, 1e-300, 3e8])


@st.composite
def meshes(draw):
    n = draw(st.integers(0, 12))
    verts = np.array(draw(st.lists(st.tuples(VALUE, VALUE, VALUE), min_size=n, max_size=n)), dtype=float).reshape(n, 3)
    m = draw(st.integers(0, 8)) if n else 0
    tris = np.array(draw(st.lists(st.integers(0, max(n - 1, 0)), min_size=3 * m, max_size=3 * m)), dtype=np.int64).reshape(m, 3)
    rgba = np.array(draw(st.lists(st.tuples(VALUE, VALUE, VALUE, VALUE), min_size=n, max_size=n)), dtype=float).reshape(n, 4)
    return verts, tris, rgba


def _sdk_entity(ns: int, ident: str, verts, tris, colour, rgba) -> SceneEntity:
    points = [Point3(x=x, y=y, z=z) for x, y, z in verts.tolist()]
    colours = None if rgba is None else [Color(r=r, g=g, b=b, a=a) for r, g, b, a in rgba.tolist()]
    tri = TriangleListPrimitive(points=points, color=colour, colors=colours, indices=tris.reshape(-1).tolist())
    return SceneEntity(timestamp=Timestamp(sec=ns // 10**9, nsec=ns % 10**9), frame_id="base", id=ident, lifetime=Duration(sec=0, nsec=0), triangles=[tri])


@settings(max_examples=60, deadline=None)
@given(mesh=meshes(), per_vertex=st.booleans(), ns=st.integers(0, 2**40), ident=st.text(max_size=20))
def test_an_entity_is_the_sdks_encoding_byte_for_byte(mesh, per_vertex, ns, ident):
    verts, tris, rgba = mesh
    colour = None if per_vertex else Color(r=0.93, g=0.9, b=0.0, a=1.0)
    sdk = _sdk_entity(ns, ident, verts, tris, colour, rgba if per_vertex else None)
    shell = SceneEntity(timestamp=Timestamp(sec=ns // 10**9, nsec=ns % 10**9), frame_id="base", id=ident, lifetime=Duration(sec=0, nsec=0))
    ours = scene_bytes.entity(shell, [scene_bytes.triangle_list(verts, tris, colour, rgba if per_vertex else None)])
    assert ours == sdk.encode()
    gone = [SceneEntityDeletion(timestamp=Timestamp(sec=1, nsec=2), type=SceneEntityDeletionType.MatchingId, id="bone/0,0,0")]
    assert scene_bytes.scene_update([ours, ours], gone) == SceneUpdate(entities=[sdk, sdk], deletions=gone).encode()


def test_a_large_mesh_reads_back_through_the_recordings_decoder():
    rng = np.random.default_rng(3)
    verts, tris = rng.normal(size=(5000, 3)), rng.integers(0, 5000, size=(9000, 3))
    shell = SceneEntity(timestamp=Timestamp(sec=0, nsec=0), frame_id="base", id="bone/1,2,3", lifetime=Duration(sec=0, nsec=0))
    data = scene_bytes.scene_update([scene_bytes.entity(shell, [scene_bytes.triangle_list(verts, tris, rgba=rng.random((5000, 4)))])], [])
    schema = SceneUpdate.get_schema()

    decode = DecoderFactory().decoder_for("protobuf", Schema(id=1, name=schema.name, encoding=schema.encoding, data=schema.data))
    (e,) = decode(data).entities
    tri = e.triangles[0]
    assert e.id == "bone/1,2,3" and len(tri.points) == 5000 and len(tri.colors) == 5000
    assert np.array_equal(np.array([[p.x, p.y, p.z] for p in tri.points]), verts)
    assert np.array_equal(np.array(tri.indices).reshape(-1, 3), tris)
