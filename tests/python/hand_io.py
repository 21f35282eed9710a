#!/usr/bin/env python3
"""Drives `tactile run` with DDS implementations nobody here wrote, and checks what comes out.

- rclpy (ROS 2 Jazzy, Fast DDS) publishes sensor_msgs/JointState on /joint_states;
- Cyclone DDS (PyPI `cyclonedds`, IDL types written below, @final = plain CDR) publishes
  xela_server_ros2/SensStream on /xServTopic, 3 ms after each joint state;
- Cyclone DDS readers receive /tactile/object and /tactile/properties
  (vision_msgs/Classification, no ROS build of vision_msgs needed).

Prints one JSON object: what was sent and received (stamps, class ids, scores, latencies).
usage: hand_io.py --frames N --rate HZ [--timeout S]
"""
import argparse
import json
import math
import os
import random
import sys
import threading
import time
from dataclasses import dataclass

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint16, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@final
@dataclass
class Taxel(IdlStruct, typename="xela_server_ros2::msg::dds_::Taxel_"):
    x: uint16
    y: uint16
    z: uint16


@final
@dataclass
class Forces(IdlStruct, typename="xela_server_ros2::msg::dds_::Forces_"):
    x: float32
    y: float32
    z: float32


@final
@dataclass
class SensorFull(IdlStruct, typename="xela_server_ros2::msg::dds_::SensorFull_"):
    message: uint32
    time: float64
    model: str
    sensor_pos: uint8
    taxels: sequence[Taxel]
    forces: sequence[Forces]


@final
@dataclass
class SensStream(IdlStruct, typename="xela_server_ros2::msg::dds_::SensStream_"):
    sensors: sequence[SensorFull]


@final
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@final
@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@final
@dataclass
class ObjectHypothesis(IdlStruct, typename="vision_msgs::msg::dds_::ObjectHypothesis_"):
    class_id: str
    score: float64


@final
@dataclass
class Classification(IdlStruct, typename="vision_msgs::msg::dds_::Classification_"):
    header: Header
    results: sequence[ObjectHypothesis]


JOINTS = [f"ah_joint{f}{j}" for f in (1, 2, 3, 0) for j in range(4)]


def joint_state():
    """A JointState of the preset's 16 joints, stamped now."""
    js = JointState()
    now = time.time_ns()
    js.header.stamp.sec, js.header.stamp.nanosec = now // 10**9, now % 10**9
    js.name = list(JOINTS)
    js.position = [0.1 + 0.01 * k for k in range(16)]
    return js


def wait_matched(tpub, jpub, readers, deadline):
    """Waits until the daemon's readers matched our writers (Cyclone `tpub`, rclpy `jpub`) and
    our `readers` its writers; by `deadline` (monotonic), returns which did not, else None."""
    while True:
        t_ok = len(tpub.get_matched_subscriptions()) >= 1
        j_ok = jpub.get_subscription_count() >= 1
        r_ok = all(len(r.get_matched_publications()) >= 1 for r in readers.values())
        if t_ok and j_ok and r_ok:
            return None
        if time.monotonic() > deadline:
            return {"tactile": t_ok, "joints": j_ok, "outputs": r_ok}
        time.sleep(0.05)


def sens_stream(i, rng):
    sensors = []
    for pos in range(1, 16):
        taxels = [Taxel(rng.randrange(20000, 40000), rng.randrange(20000, 40000), rng.randrange(20000, 40000))
                  for _ in range(16)]
        sensors.append(SensorFull(message=i, time=time.time(), model="uSPa46" if pos < 13 else "uSCu",
                                  sensor_pos=pos, taxels=taxels, forces=[]))
    return SensStream(sensors=sensors)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--empty", type=int, default=0,
                    help="then publish this many SensStream with no sensors (dropped: missing_patches)")
    args = ap.parse_args()
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    rng = random.Random(5)

    rclpy.init()
    node = rclpy.create_node("hand_io_joints")
    jpub = node.create_publisher(JointState, "/joint_states",
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                            history=HistoryPolicy.KEEP_LAST))
    spin = threading.Thread(target=rclpy.spin, args=(node,), daemon=True)
    spin.start()

    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(max_blocking_time=1_000_000_000), Policy.History.KeepLast(200))
    tpub = DataWriter(dp, Topic(dp, "rt/xServTopic", SensStream), qos=reliable)
    received = {"object": [], "properties": []}
    readers = {
        "object": DataReader(dp, Topic(dp, "rt/tactile/object", Classification), qos=reliable),
        "properties": DataReader(dp, Topic(dp, "rt/tactile/properties", Classification), qos=reliable),
    }
    stop = threading.Event()

    def read_loop():
        while not stop.is_set():
            got = False
            for key, r in readers.items():
                for s in r.take(N=100):
                    if not isinstance(s, Classification):  # InvalidSample when a writer leaves
                        continue
                    got = True
                    received[key].append({
                        "recv_wall_ns": time.time_ns(),
                        "stamp_ns": s.header.stamp.sec * 10**9 + s.header.stamp.nanosec,
                        "frame_id": s.header.frame_id,
                        "results": [[h.class_id, h.score] for h in s.results],
                    })
            if not got:
                time.sleep(0.0005)

    reader = threading.Thread(target=read_loop, daemon=True)
    reader.start()

    # Wait until the daemon's readers matched our writers, and our readers its writers.
    missing = wait_matched(tpub, jpub, readers, time.monotonic() + args.timeout)
    if missing is not None:
        print(json.dumps({"error": "no match", **missing}))
        sys.exit(2)
    time.sleep(1.0)  # the peers match back (volatile durability)

    # A first joint state well before the first tactile message: the two come over different
    # DDS implementations and may arrive in either order.
    jpub.publish(joint_state())
    time.sleep(0.02)
    sent = []
    period = 1.0 / args.rate
    t0 = time.monotonic()
    for i in range(args.frames):
        due = t0 + i * period
        while time.monotonic() < due:
            time.sleep(max(0.0, min(0.001, due - time.monotonic())))
        jpub.publish(joint_state())
        time.sleep(0.003)
        msg = sens_stream(i, rng)
        sent.append({"send_wall_ns": time.time_ns()})
        tpub.write(msg)

    for _ in range(args.empty):
        tpub.write(SensStream(sensors=[]))
        time.sleep(0.01)

    # Wait for the outputs.
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        if len(received["object"]) >= args.frames and len(received["properties"]) >= args.frames:
            break
        time.sleep(0.05)
    time.sleep(0.3)
    stop.set()
    reader.join(timeout=2)
    print(json.dumps({"sent": sent, "received": received}))
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
