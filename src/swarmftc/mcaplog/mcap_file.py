"""``run.mcap``: a run's ROS 2 topics (:mod:`~swarmftc.mcaplog.team`) in an MCAP file,
``ros2msg`` schemas and CDR messages (profile ``ros2``), zstd chunks; the scenario and the
summary as metadata records. Foxglove opens it as it is; ``ros2 bag`` tools read it."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..extras import import_from
from . import ros2
from .team import team_messages, topics


def write_mcap(result, path: str | Path) -> Path:
    """Write ``path`` (whole or absent: a temporary file renamed) and return it."""
    writer_mod = import_from("mcap", "mcap.writer", "MCAP logs (--mcap)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            w = writer_mod.Writer(fh, compression=writer_mod.CompressionType.ZSTD)
            w.start(profile="ros2", library="swarmftc")
            schemas = {t: w.register_schema(name=t, encoding="ros2msg",
                                            data=ros2.schema_text(t).encode())
                       for t in ros2.TYPES}
            channels = {topic: w.register_channel(topic=topic, message_encoding="cdr",
                                                  schema_id=schemas[kind])
                        for topic, kind in topics(result).items()}
            seq = dict.fromkeys(channels, 0)
            for t, topic, kind, msg in team_messages(result):
                ns = ros2.nanoseconds(t)
                w.add_message(channels[topic], log_time=ns, publish_time=ns,
                              data=ros2.encode(msg, kind), sequence=seq[topic])
                seq[topic] += 1
            w.add_metadata("scenario", {"name": result.design.scenario.name,
                                        "json": result.design.scenario.model_dump_json()})
            w.add_metadata("summary", {"json": json.dumps(result.summary())})
            w.finish()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_mcap(path: str | Path):
    """(channels {topic: schema name}, messages [(topic, log time ns, decoded message)],
    metadata {name: dict}) of an MCAP file this module wrote."""
    reader_mod = import_from("mcap", "mcap.reader", "reading MCAP logs")
    with open(path, "rb") as fh:
        reader = reader_mod.make_reader(fh)
        summary = reader.get_summary()
        channels = {c.topic: summary.schemas[c.schema_id].name
                    for c in summary.channels.values()}
        messages = [(channel.topic, message.log_time, ros2.decode(message.data, schema.name))
                    for schema, channel, message in reader.iter_messages(log_time_order=True)]
        fh.seek(0)
        metadata = {m.name: dict(m.metadata) for m in reader_mod.make_reader(fh).iter_metadata()}
    return channels, messages, metadata


__all__ = ["read_mcap", "write_mcap"]
