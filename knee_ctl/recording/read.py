"""A run.mcap read back with the ``mcap`` library: a finished file, or what a killed run left.

The file is read record by record (``mcap.stream_reader.StreamReader``, CRCs checked), so a
file cut off in the middle of a chunk yields every whole chunk before the cut; ``complete``
says whether the file reached its footer. JSON messages are parsed, and protobuf ones
(Foxglove's well-known schemas) decoded with ``mcap_protobuf``'s decoder from the schema in
the file itself.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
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


def read_recording(path: str | Path, topics: Collection[str] | None = None) -> Recorded:
    """Every message of `path` (of `topics` only, when given), protobuf and JSON decoded."""
    out = Recorded()
    schemas: dict[int, Schema] = {}
    chans: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    chans[rec.id] = rec
                    s = schemas.get(rec.schema_id)
                    if topics is not None and rec.topic not in topics:
                        continue
                    if rec.topic not in out.topics:
                        out.topics[rec.topic] = Topic(s.name if s else "", s.encoding if s else "", rec.message_encoding, bytes(s.data) if s else b"")
                    if rec.message_encoding == "protobuf":
                        decoders[rec.id] = factory.decoder_for(rec.message_encoding, s)
                elif isinstance(rec, Message):
                    c = chans[rec.channel_id]
                    if topics is not None and c.topic not in topics:
                        continue
                    t = out.topics[c.topic]
                    t.log_times.append(rec.log_time)
                    t.messages.append((rec.channel_id, bytes(rec.data)))
                elif isinstance(rec, Metadata):
                    out.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    out.attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Footer):
                    out.complete = True
        except (McapError, EOFError, ValueError) as e:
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
    from knee_ctl.wire.messages import REJECTIONS, SAFE_CAUSES, STATE_COLUMNS

    causes = {n: i for i, n in enumerate(SAFE_CAUSES)}
    rejections = {n: i for i, n in enumerate(REJECTIONS)}
    vectors = {"q": "q", "dq": "dq", "q_d": "q_d", "effort": "effort", "force_n": "force_n", "counts": "encoder_counts", "adc": "adc_codes", "dac": "dac_codes"}
    out = np.zeros((len(states), len(STATE_COLUMNS)))
    for j, col in enumerate(STATE_COLUMNS):
        stem, last = col[:-1], col[-1:]
        if col == "safe_cause":
            out[:, j] = [causes[m[col]] for m in states]
        elif col == "last_rejection":
            out[:, j] = [rejections[m[col]] for m in states]
        elif last.isdigit() and stem in vectors:
            if last == "0" and len(states):  # the vector's three columns at once (they follow each other)
                out[:, j : j + 3] = [m[vectors[stem]] for m in states]
        else:
            out[:, j] = [m[col] for m in states]
    return out


def host_table(cycles: list[dict[str, Any]]) -> np.ndarray:
    """The host-cycle records back as host_cycles rows (``write.HOST_COLUMNS``)."""
    keys = ("state_tick", "time_s", "cmd_seq", "compute_s", "zone", "distance_m", "rearm")
    return np.array([[float(m[k]) for k in keys] for m in cycles], dtype=float).reshape(-1, len(keys))
