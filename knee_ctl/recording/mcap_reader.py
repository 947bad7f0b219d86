"""A run.mcap read back with the ``mcap`` library: a finished file, or what a killed run left.

The file is read record by record (``mcap.stream_reader.StreamReader``, CRCs checked), so a
file cut off in the middle of a chunk yields every whole chunk before the cut; ``complete``
says whether the file reached its footer. JSON messages are parsed, and protobuf ones
(Foxglove's well-known schemas) decoded with ``mcap_protobuf``'s decoder from the schema in
the file itself.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap_protobuf.decoder import DecoderFactory

#: msgspec's JSON decoder: the standard library's values (floats correctly rounded, so every
#: float64 reads back exactly) at a few times its speed; a run holds a message per tick.
_json = msgspec.json.Decoder().decode


@dataclass
class Topic:
    """One channel's schema and messages, in log-time order."""

    schema_name: str
    schema_encoding: str
    message_encoding: str
    schema_data: bytes
    log_times: list[int] = field(default_factory=list)
    messages: list[Any] = field(default_factory=list)


@dataclass
class Recorded:
    topics: dict[str, Topic] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    #: The file reached its footer (a run that ended); False: a killed run's file, read up to
    #: its last whole chunk.
    complete: bool = False
    #: Why the reading stopped early (None for a complete file).
    cut: str | None = None

    def messages(self, topic: str) -> list[Any]:
        """The topic's messages, in log-time order ([] when the file has none of them)."""
        return self.topics[topic].messages if topic in self.topics else []

    def count(self, topic: str) -> int:
        return len(self.messages(topic))

    @property
    def epoch_ns(self) -> int:
        """The epoch time of the target's time 0 (the run's metadata)."""
        return int(self.metadata["knee_ctl"]["epoch_ns_at_tick0"])


#: A Message record's fixed fields: channel id, sequence, log time, publish time.
_MESSAGE = struct.Struct("<HIQQ")
_RECORD = struct.Struct("<BQ")


def _chunk_data(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed and checked against its CRC (as mcap's reader does)."""
    if chunk.compression == "zstd":
        import zstandard

        data: bytes = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:
        raise UnsupportedCompressionError(chunk.compression)
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CRCValidationError(expected=chunk.uncompressed_crc, actual=zlib.crc32(data), record=chunk)
    return data


def _chunk_records(chunk: Chunk) -> Iterator[Schema | Channel | tuple[int, int, bytes]]:
    """A chunk's schemas and channels (mcap's own records) and its messages as (channel id,
    log time, data): the messages, a chunk's thousands of records, are cut out of the bytes
    directly rather than read field by field through a stream (a third of a run's end)."""
    data = _chunk_data(chunk)
    view = memoryview(data)
    pos, end = 0, len(data)
    while pos < end:
        opcode, length = _RECORD.unpack_from(data, pos)
        body = pos + _RECORD.size
        pos = body + length
        if pos > end:
            raise McapError(f"a record of {length} bytes runs past the end of its chunk")
        if opcode == Opcode.MESSAGE:
            channel_id, _, log_time, _ = _MESSAGE.unpack_from(data, body)
            yield channel_id, log_time, bytes(view[body + _MESSAGE.size : pos])
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            stream = ReadDataStream(BytesIO(view[body:pos]))
            yield Schema.read(stream) if opcode == Opcode.SCHEMA else Channel.read(stream)


def read_recording(path: str | Path, topics: Collection[str] | None = None) -> Recorded:
    """Every message of `path` (of `topics` only, when given), protobuf and JSON decoded."""
    out = Recorded()
    schemas: dict[int, Schema] = {}
    chans: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()

    def take(rec: Any) -> None:
        if isinstance(rec, tuple):  # a message cut out of its chunk
            channel_id, log_time, data = rec
            c = chans[channel_id]
            if topics is None or c.topic in topics:
                t = out.topics[c.topic]
                t.log_times.append(log_time)
                t.messages.append((channel_id, data))
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            chans[rec.id] = rec
            s = schemas.get(rec.schema_id)
            if topics is not None and rec.topic not in topics:
                return
            if rec.topic not in out.topics:
                out.topics[rec.topic] = Topic(s.name if s else "", s.encoding if s else "", rec.message_encoding, bytes(s.data) if s else b"")
            if rec.message_encoding == "protobuf":
                decoders[rec.id] = factory.decoder_for(rec.message_encoding, s)
        elif isinstance(rec, Message):
            take((rec.channel_id, rec.log_time, bytes(rec.data)))
        elif isinstance(rec, Chunk):
            for inner in _chunk_records(rec):
                take(inner)
        elif isinstance(rec, Metadata):
            out.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Attachment):
            out.attachments[rec.name] = bytes(rec.data)
        elif isinstance(rec, Footer):
            out.complete = True

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True, emit_chunks=True).records:
                take(rec)
        except (McapError, EOFError, ValueError, struct.error) as e:
            out.cut = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
    # Decoded after the stream: a message that does not decode is an error (ValueError and
    # the decoders' own), never taken for the cut of a killed run.
    for t in out.topics.values():
        if t.message_encoding == "json":
            t.messages = [_json(data) for _, data in t.messages]
        else:
            t.messages = [decoders[cid](data) for cid, data in t.messages]
    for t in out.topics.values():
        order = sorted(range(len(t.log_times)), key=t.log_times.__getitem__)
        t.log_times = [t.log_times[i] for i in order]
        t.messages = [t.messages[i] for i in order]
    return out


def telemetry_table(states: list[dict[str, Any]]) -> np.ndarray:
    """The ``knee_ctl.State`` messages back as telemetry rows (STATE_COLUMNS), exactly: JSON
    keeps every float64."""
    from operator import itemgetter

    from knee_ctl.wire.messages import REJECTIONS, SAFE_CAUSES, STATE_COLUMNS

    causes = {n: i for i, n in enumerate(SAFE_CAUSES)}
    rejections = {n: i for i, n in enumerate(REJECTIONS)}
    vectors = {"q": "q", "dq": "dq", "q_d": "q_d", "effort": "effort", "force_n": "force_n", "counts": "encoder_counts", "adc": "adc_codes", "dac": "dac_codes"}
    out = np.zeros((len(states), len(STATE_COLUMNS)))
    if not states:
        return out
    # The plain numbers all at once (one getter a message), then the named and vector columns.
    plain = [j for j, col in enumerate(STATE_COLUMNS) if col not in ("safe_cause", "last_rejection") and not (col[-1:].isdigit() and col[:-1] in vectors)]
    get = itemgetter(*(STATE_COLUMNS[j] for j in plain))
    out[:, plain] = np.array([get(m) for m in states], dtype=float).reshape(len(states), len(plain))
    out[:, STATE_COLUMNS.index("safe_cause")] = [causes[m["safe_cause"]] for m in states]
    out[:, STATE_COLUMNS.index("last_rejection")] = [rejections[m["last_rejection"]] for m in states]
    for stem, key in vectors.items():
        j = STATE_COLUMNS.index(f"{stem}0")  # the vector's three columns follow each other
        out[:, j : j + 3] = [m[key] for m in states]
    return out


def host_table(cycles: list[dict[str, Any]]) -> np.ndarray:
    """The host-cycle records back as host_cycles rows (``write.HOST_COLUMNS``)."""
    keys = ("state_tick", "time_s", "cmd_seq", "compute_s", "zone", "distance_m", "rearm")
    return np.array([[float(m[k]) for k in keys] for m in cycles], dtype=float).reshape(-1, len(keys))
