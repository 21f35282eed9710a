#!/usr/bin/env python3
"""Reads a rosbag2 bag with PyPI `rosbags` and prints every message as one JSON line.

Types are taken from the bag itself (the message definitions stored in it), so a bag whose
definitions rosbags cannot parse, or whose CDR does not match them, fails here. Output lines:
{"topic", "type", "log_time_ns", "message": {...fields...}}; a first line {"bag": {...}}
gives the bag's topics and counts as rosbags sees them.
"""
import json
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def plain(value):
    if hasattr(value, "__msgtype__"):
        return {k: plain(getattr(value, k)) for k in value.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def main():
    path = Path(sys.argv[1])
    store = get_typestore(Stores.EMPTY)
    with AnyReader([path], default_typestore=store) as reader:
        topics = {c.topic: {"type": c.msgtype, "count": c.msgcount} for c in reader.connections}
        print(json.dumps({"bag": {"topics": topics, "message_count": reader.message_count,
                                  "start_ns": reader.start_time, "end_ns": reader.end_time}}))
        for conn, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            print(json.dumps({"topic": conn.topic, "type": conn.msgtype, "log_time_ns": timestamp,
                              "message": plain(msg)}))


if __name__ == "__main__":
    main()
