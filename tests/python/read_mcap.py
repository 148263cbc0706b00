"""Independent check of an exc MCAP log with the official Python reader (pip install mcap).

Prints JSON: {"topics": {topic: {"count": n, "schema": name, "encoding": e,
"first_seq": {source: seq}, "last_seq": {source: seq}, "gaps": n (jumps in a source's
sequence numbers, in file order), "out_of_order": n}}, "metadata": {...}}.
Exits non-zero if the file is not a valid, complete MCAP file with a summary, or a
chunk CRC does not match.
"""

import json
import sys

from mcap.reader import make_reader


def main(path):
    topics = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            raise SystemExit(f"{path}: no summary section (not finished or recovered)")
        # File order is the order the recorder received them in: per source the sequence
        # numbers rise by one unless something was lost. (Log-time order would reorder a
        # channel whose stamps are those of what each message answers.)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            entry = topics.setdefault(
                channel.topic,
                {
                    "count": 0,
                    "schema": schema.name if schema else None,
                    "encoding": channel.message_encoding,
                    "first_seq": {},
                    "last_seq": {},
                    "gaps": 0,
                    "out_of_order": 0,
                },
            )
            entry["count"] += 1
            body = json.loads(message.data)
            header = body.get("header", {})
            source, seq = header.get("source"), header.get("seq")
            if source is not None and seq is not None:
                last = entry["last_seq"].get(source)
                if last is None:
                    entry["first_seq"][source] = seq
                elif seq > last + 1:
                    entry["gaps"] += 1
                elif seq <= last:
                    entry["out_of_order"] += 1
                entry["last_seq"][source] = seq
            if message.log_time != header.get("stamp_ns", message.log_time):
                raise SystemExit(f"{path}: log_time differs from the message stamp")
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    print(json.dumps({"topics": topics, "metadata": metadata,
                      "message_count": summary.statistics.message_count}))


if __name__ == "__main__":
    main(sys.argv[1])
