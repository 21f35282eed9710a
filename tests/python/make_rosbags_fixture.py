#!/usr/bin/env python3
"""Writes a rosbag2 bag of XELA SensStream and JointState messages with PyPI `rosbags`.

The messages are serialised by rosbags' own CDR implementation (not by this project), half of
them little endian and half big endian, and written by rosbags' own bag writer. Beside the bag,
`expected.json` lists every message's field values so a test can check that the project's
bag reader and decoders read back exactly the same values.

usage: make_rosbags_fixture.py OUT_DIR --storage mcap|sqlite3 [--messages N] [--seed S]
"""
import argparse
import json
import random

import numpy as np
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

ROOT = Path(__file__).resolve().parents[2]
XELA = ROOT / "msgs" / "reference" / "xela_server_ros2" / "msg"

ROS2_JOINTS = [f"ah_joint{f}{j}" for f in (1, 2, 3, 0) for j in range(4)]


def typestore_with_xela():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ("Taxel", "Forces", "SensorFull", "SensStream"):
        text = (XELA / f"{name}.msg").read_text()
        types.update(get_types_from_msg(text, f"xela_server_ros2/msg/{name}"))
    store.register(types)
    return store


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    ap.add_argument("--messages", type=int, default=40)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    store = typestore_with_xela()
    T = store.types
    Taxel = T["xela_server_ros2/msg/Taxel"]
    Forces = T["xela_server_ros2/msg/Forces"]
    SensorFull = T["xela_server_ros2/msg/SensorFull"]
    SensStream = T["xela_server_ros2/msg/SensStream"]
    JointState = T["sensor_msgs/msg/JointState"]
    Header = T["std_msgs/msg/Header"]
    Time = T["builtin_interfaces/msg/Time"]

    out = Path(args.out)
    bag = out / "bag"
    plugin = StoragePlugin.MCAP if args.storage == "mcap" else StoragePlugin.SQLITE3
    expected = []
    t0 = 1_700_000_000_000_000_000
    with Writer(bag, version=9, storage_plugin=plugin) as writer:
        tactile = writer.add_connection("/xServTopic", SensStream.__msgtype__, typestore=store)
        joints = writer.add_connection("/joint_states", JointState.__msgtype__, typestore=store)
        for i in range(args.messages):
            little = i % 2 == 0
            stamp = t0 + i * 10_000_000
            # A joint state 3 ms before each tactile message.
            positions = [round(rng.uniform(-0.4, 1.5), 6) for _ in ROS2_JOINTS]
            names = list(ROS2_JOINTS)
            order = list(range(16))
            rng.shuffle(order)  # joints are matched by name, not position
            js = JointState(
                header=Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="hand"),
                name=[names[k] for k in order],
                position=np.array([positions[k] for k in order], dtype=np.float64),
                velocity=np.array([0.5 * positions[k] for k in order], dtype=np.float64),
                effort=np.array([], dtype=np.float64),
            )
            writer.write(joints, stamp - 3_000_000, bytes(store.serialize_cdr(js, JointState.__msgtype__, little_endian=little)))
            expected.append({
                "topic": "/joint_states", "log_time_ns": stamp - 3_000_000, "little_endian": little,
                "frame_id": "hand", "stamp_sec": stamp // 10**9, "stamp_nanosec": stamp % 10**9,
                "name": js.name, "position": js.position.tolist(), "velocity": js.velocity.tolist(),
            })
            sensors = []
            exp_sensors = []
            positions_order = list(range(1, 16))
            rng.shuffle(positions_order)  # sensors may come in any order
            for pos in positions_order:
                taxels = [(rng.randrange(0, 65536), rng.randrange(0, 65536), rng.randrange(0, 65536)) for _ in range(16)]
                forces = [(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 5)) for _ in range(16)] if i % 5 == 0 else []
                sensors.append(SensorFull(
                    message=i, time=stamp / 1e9, model="uSPa46" if pos < 13 else "uSCu",
                    sensor_pos=pos,
                    taxels=[Taxel(x=x, y=y, z=z) for x, y, z in taxels],
                    forces=[Forces(x=x, y=y, z=z) for x, y, z in forces],
                ))
                exp_sensors.append({"sensor_pos": pos, "message": i, "time": stamp / 1e9,
                                    "model": sensors[-1].model, "taxels": taxels,
                                    "forces": [[float(v) for v in f] for f in forces]})
            msg = SensStream(sensors=sensors)
            writer.write(tactile, stamp, bytes(store.serialize_cdr(msg, SensStream.__msgtype__, little_endian=little)))
            expected.append({"topic": "/xServTopic", "log_time_ns": stamp, "little_endian": little,
                             "sensors": exp_sensors})
    (out / "expected.json").write_text(json.dumps(expected))


if __name__ == "__main__":
    main()
